"""A flood of bad messages on one topic starves neither topic (real Fast DDS).

Another process floods ``/joint_states`` with NaN joint states at 5 kHz (25 times the
clean joint rate) while clean dwells are published on both topics. Dropping a bad
message costs a counter (no status copy, no log call per drop) and the pump takes the
two subscriptions in turn, so every dwell becomes a sample and the poses of the dwells
are accepted, nearly all of them; the flood is counted under ``nan``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    feed_dwells,
    node_rig,
    publish_dwell,
    wait_until_received,
    without_middleware_log,
)

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
FLOOD_RATE = 5000.0  # Hz
DWELLS = 5
POSES_A_DWELL = 40  # 0.2 s at 200 Hz (publish_dwell's defaults)

FLOOD = """
import math, sys, time
from pathlib import Path
import rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
domain, rate, stop, names = int(sys.argv[1]), float(sys.argv[2]), Path(sys.argv[3]), sys.argv[4:]
context = rclpy.Context()
rclpy.init(context=context, domain_id=domain)
node = rclpy.create_node("flood", context=context)
pub = node.create_publisher(JointState, "/joint_states", 100)
msg = JointState(name=names, position=[math.nan] * len(names))
msg.header.stamp.sec = int(time.time())
raw = serialize_message(msg)  # published as bytes: the flood costs its sender little
sent, start = 0, time.monotonic()
while not stop.exists():
    due = (time.monotonic() - start) * rate
    while sent < due:
        pub.publish(raw)
        sent += 1
    time.sleep(0.001)
print(sent, sent / (time.monotonic() - start), flush=True)
node.destroy_node()
rclpy.shutdown(context=context)
"""


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002",
              "status_period:=0.1"]
    tmp = tmp_path_factory.mktemp("flood")
    with node_rig(tmp, DOMAIN_ID, params, "test_flood_client") as client:
        assert client.spin_until(lambda: client.statuses, GUARD), client.process.output()
        client.last_stamp = wait_until_received(client, lambda: client.statuses[-1],
                                                client.joints, client.poses, TRUTH)
        client.tmp = tmp
        yield client


def test_a_joint_state_flood_starves_no_stream(rig) -> None:
    def rejected_nan() -> int:
        last = rig.statuses[-1]
        return dict(zip(last.rejected_reasons, last.rejected_counts, strict=True))["nan"]

    stop = rig.tmp / "stop_flood"
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(DOMAIN_ID), str(FLOOD_RATE),
                              str(stop), *TRUTH.joint_names], stdout=subprocess.PIPE,
                             text=True)  # this process's ROS environment (node_rig's)
    try:
        nan_before = rejected_nan()
        assert rig.spin_until(lambda: rejected_nan() > nan_before + 1000, GUARD), \
            "the flood never reached the node"
        thetas = random_theta(TRUTH, DWELLS, np.random.default_rng(8))
        rng = np.random.default_rng(9)
        ratios: list[float] = []

        def publish(k: int, first: float) -> float:
            poses_before = rig.statuses[-1].poses
            stamp = publish_dwell(rig.joints, rig.poses, TRUTH, thetas[k], first,
                                  sigma_p=2e-5, sigma_o=2e-4, rng=rng)
            rig.spin_for(0.5)  # the node counts them; its status comes every 0.1 s
            ratios.append((rig.statuses[-1].poses - poses_before) / POSES_A_DWELL)
            return stamp

        feed_dwells(rig, lambda: rig.statuses[-1].samples, publish, DWELLS,
                    rig.last_stamp, timeout=5.0, tries=3)
        nan_during = rejected_nan() - nan_before
    finally:
        stop.touch()
        out, _ = flood.communicate(timeout=GUARD)
    sent, rate = without_middleware_log(out)[0].split()
    print(f"flood: {sent} messages at {float(rate):.0f} Hz, {nan_during} counted as nan "
          f"during the dwells; poses accepted per dwell (of {POSES_A_DWELL}): "
          f"{[round(r * POSES_A_DWELL) for r in ratios]}")
    assert rig.process.alive()
    assert rig.statuses[-1].samples == DWELLS
    assert min(ratios) >= 0.5 and np.median(ratios) >= 0.9, ratios
    assert "Traceback" not in rig.process.output()
