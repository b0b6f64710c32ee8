"""The node's shared state under concurrency, on a real CalibrationNode in this process
(its own rclpy context on loopback Fast DDS; no part replaced).

- ``identify()`` returns the outcome of its own call: ``~/run_plan`` verifies the model
  its own fit made, even when another identification ends between that fit and the
  moment the run looks at the result (forced here: the first caller is held right after
  its fit until a second one has finished).
- ``~/markers`` draws every new calibrated model, also one that CPython puts at the
  address of a model already freed (the view keys on the identification's serial
  number, not on ``id(model)``).
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_domain import domain_id
from ros_rig import GUARD, own_context

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv

pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs is not installed: no ~/markers")

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")


def se3_normalised(w: np.ndarray) -> np.ndarray:
    return np.asarray(w, dtype=float) / np.linalg.norm(w)


def _node(tmp: Path, cls: type, context: Any) -> Any:
    log = tmp / "session" / "samples.csv"
    log.parent.mkdir(parents=True)
    rng = np.random.default_rng(71)
    theta = random_theta(TRUTH, 60, rng)
    write_samples_csv(log, Samples(TRUTH.joint_names, theta,
                                   measure(TRUTH, theta, 0.02, 2e-4, rng),
                                   np.arange(60, dtype=float)), "mm")
    return cls(context=context, parameter_overrides=[
        Parameter("model", value=str(CONFIG / "nominal.yaml")),
        Parameter("sample_log", value=str(log)), Parameter("next_pose_candidates", value=0)])


@pytest.fixture()
def context():
    with own_context(DOMAIN_ID) as context:
        yield context


def test_identify_returns_its_own_outcome_when_another_ends_first(tmp_path: Path,
                                                                   context: Any) -> None:
    from poe_calibration.ros.node import CalibrationNode

    class Held(CalibrationNode):
        """Holds the thread ``held`` at its first clock read after ``armed`` is set (in
        identify(): right after its fit) until ``release`` is set."""

        held: threading.Thread | None = None
        armed = threading.Event()
        release = threading.Event()

        def get_clock(self) -> Any:
            if threading.current_thread() is self.held and self.armed.is_set():
                self.armed.clear()
                self.release.wait(GUARD)
            return super().get_clock()

    node = _node(tmp_path, Held, context)
    got: dict[str, Any] = {}
    try:
        def first() -> None:
            node.armed.set()
            got["first"], _ = node.identify("free")

        node.held = threading.Thread(target=first)
        node.held.start()
        deadline = time.monotonic() + GUARD
        while not node.build_status().identifying and time.monotonic() < deadline:
            time.sleep(0.01)  # the first fit is running
        # the second identification runs once the first's fit released the lock, and
        # ends while the first caller is still held
        got["second"], _ = node.identify("projection")
        node.release.set()
        node.held.join(GUARD)
    finally:
        node.stop()
        node.destroy_node()
    assert got["first"].success and got["second"].success
    assert got["first"].result.method == "free", got["first"].message
    assert got["second"].result.method == "projection"
    assert node.access.calibrated()[0] == 2


def test_markers_draw_each_new_model_even_at_a_reused_address(tmp_path: Path,
                                                              context: Any) -> None:
    from visualization_msgs.msg import MarkerArray

    from poe_calibration.ros.markers import joint_axes
    from poe_calibration.ros.node import CalibrationNode

    node = _node(tmp_path, CalibrationNode, context)
    client = rclpy.create_node("markers_client", context=context)
    arrays: list[Any] = []
    latched = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    client.create_subscription(MarkerArray, "/poe_calibration/markers", arrays.append,
                               latched)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    addresses: list[int] = []
    try:
        def spin_until(done: Any) -> bool:
            for _ in range(int(GUARD / 0.05)):
                if done():
                    return True
                executor.spin_once(timeout_sec=0.05)
            return bool(done())

        for k in range(6):
            # two calibrations between two updates: the drawn model is freed by the
            # first, and CPython gives its address to the second's model, made next
            twist = TRUTH.joints[0].twist.copy()
            twist[3:] = se3_normalised(twist[3:] + np.array([0.0, 0.01 * (k + 1), 0.0]))
            joints = (replace(TRUTH.joints[0], twist=twist), *TRUTH.joints[1:])
            node.access.calibrated_with(replace(TRUTH))  # the drawn one freed
            model = replace(TRUTH, joints=joints)
            addresses.append(id(model))
            node.access.calibrated_with(model)
            want = joint_axes(model)[1][0]
            del model
            node.view.update()

            def drawn(want: np.ndarray = want) -> bool:
                axes = [m for a in arrays[-1:] for m in a.markers
                        if m.ns == "axes_calibrated" and m.id == 0]
                if not axes:
                    return False
                p, q = axes[0].points
                d = np.array([q.x - p.x, q.y - p.y, q.z - p.z])
                return bool(np.allclose(d / np.linalg.norm(d), want, atol=1e-9))

            assert spin_until(drawn), f"model {k} was never drawn"
    finally:
        executor.shutdown()
        client.destroy_node()
        node.stop()
        node.destroy_node()
    reused = sum(a == b for a, b in itertools.pairwise(addresses))
    print(f"{reused} of {len(addresses) - 1} new models at the address of the one drawn")
    assert reused, "no address was reused: the case this test is for did not happen"
