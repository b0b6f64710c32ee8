"""calibration_node keeps capturing while ~/identify works on a large buffer.

The node resumes a log of 12 000 samples, so an identification (method auto) takes
seconds; while it runs, ~/status keeps coming (identifying: true) and a new dwell
becomes a sample before the identify answer arrives. The answer uses the snapshot taken
when it was called.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from poe_calibration_msgs.srv import Identify
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    node_rig,
    publish_dwell,
    wait_until_received,
)

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
BUFFERED = 12_000


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("nonblocking")
    log = tmp / "session" / "samples.csv"
    log.parent.mkdir()
    rng = np.random.default_rng(41)
    theta = random_theta(TRUTH, BUFFERED, rng)
    write_samples_csv(log, Samples(TRUTH.joint_names, theta, measure(TRUTH, theta, 0.02, 2e-4, rng),
                                   np.arange(BUFFERED, dtype=float)), "mm")
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.1"]
    with node_rig(tmp, DOMAIN_ID, params, "test_nonblocking_client") as client:
        assert client.spin_until(lambda: client.statuses, GUARD), client.process.output()
        client.last_stamp = wait_until_received(client, lambda: client.statuses[-1],
                                                client.joints, client.poses, TRUTH)
        yield client


def test_samples_are_captured_while_identify_runs(rig):
    assert rig.statuses[-1].samples == BUFFERED
    future = rig.call_async(Identify, "/poe_calibration/identify", Identify.Request())
    started = time.monotonic()
    assert rig.spin_until(lambda: rig.statuses[-1].identifying or future.done(), GUARD)
    assert not future.done(), "identification ended too soon to show anything"

    theta = random_theta(TRUTH, 1, np.random.default_rng(42))[0]

    def captured_or_answered() -> bool:
        return rig.statuses[-1].samples == BUFFERED + 1 or future.done()

    stamp, deadline = max(time.time(), rig.last_stamp + 0.05), time.monotonic() + GUARD
    while not captured_or_answered() and time.monotonic() < deadline:
        # sent again while not captured (best-effort streams); the same still pose is
        # never a second sample
        stamp = publish_dwell(rig.joints, rig.poses, TRUTH, theta, stamp + 0.05,
                              sigma_p=2e-5, sigma_o=2e-4)
        rig.spin_until(captured_or_answered, 1.0)
    assert captured_or_answered()
    captured_at = time.monotonic() - started
    assert not future.done(), (f"the dwell was only captured after identify answered "
                               f"({captured_at:.2f} s)")
    assert rig.statuses[-1].identifying
    # 12,000 samples, every candidate model: a minute or more when the machine is busy
    assert rig.spin_until(future.done, 10 * GUARD)
    answered_at = time.monotonic() - started
    response = future.result()
    assert response.success, response.message
    assert response.model.samples_used == BUFFERED  # the snapshot taken at the call
    assert captured_at < answered_at
    assert rig.spin_until(lambda: not rig.statuses[-1].identifying, GUARD), (
        f"{len(rig.statuses)} statuses, the last: {rig.statuses[-1]}\n"
        + rig.process.output())


def test_markers_draw_an_even_spread_of_a_large_buffer(rig):
    """~/markers of 12 000 samples draws MAX_SHOWN of them, the first and the newest
    included, at the logged measured positions (m)."""
    pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs is not installed: the node publishes "
                        "no ~/markers (make setup builds it where it is missing)")
    from visualization_msgs.msg import MarkerArray

    from poe_calibration.ros.markers import MAX_SHOWN

    latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    arrays: list = []
    rig.node.create_subscription(MarkerArray, "/poe_calibration/markers", arrays.append,
                                 latched)
    logged = read_samples_csv(rig.log, TRUTH.joint_names)
    position = logged.poses[:, :3, 3] * TRUTH.metres_per_unit

    def measured() -> list:
        found = [m for a in arrays[-1:] for m in a.markers if m.ns == "measured"]
        return found[0].points if found and len(found[0].points) == MAX_SHOWN else []

    assert rig.spin_until(measured, GUARD), [len(a.markers) for a in arrays]
    drawn = np.array([[p.x, p.y, p.z] for p in measured()])
    assert len(logged) > MAX_SHOWN
    np.testing.assert_allclose(drawn[0], position[0], atol=1e-9)
    np.testing.assert_allclose(drawn[-1], position[-1], atol=1e-9)
    # every drawn point is a logged sample's, spread over the whole buffer
    nearest = np.argmin(np.linalg.norm(position[None] - drawn[:, None], axis=2), axis=1)
    assert np.all(np.diff(nearest) > 0) and np.max(np.diff(nearest)) < 2 * len(logged) / MAX_SHOWN
