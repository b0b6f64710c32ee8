"""One session policy: the live node and the replay capture the same samples.

The same message stream goes to ``calibration_node`` (its console script, over Fast DDS
on loopback) and, through the MCAP bag the node records of what it received, to the
replay (``replay_bag``). The stream has dwells with header stamps and dwells with zero
stamps (the receive time is used: the node's recorder log time, the bag's log time),
malformed, late and future-stamped messages, poses in another frame, and, in point
mode, target points whose frame_id names no model target (the ``point_target`` rule).
Node and replay must give identical samples (joints, poses, stamps, targets) and
identical accepted and rejected counts.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped
from poe_calibration_msgs.msg import CalibrationStatus
from ros_domain import domain_id
from ros_rig import (
    NodeProcess,
    RosClient,
    ros_environment,
    script,
    shm_clean,
    target_point_si,
    tool_pose_si,
    wait_until_received,
)
from sensor_msgs.msg import JointState

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target, random_theta
from poe_calibration.io.bags import replay_bag
from poe_calibration.io.model_yaml import load_model, save_model
from poe_calibration.io.samples_csv import read_samples_csv, write_points_csv, write_samples_csv
from poe_calibration.ros.conversions import joint_state_msg, point_stamped_msg, pose_stamped_msg
from poe_calibration.session import REJECTION_REASONS, SessionConfig

CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TARGETS = ("T0", "T1", "T2")
FALLBACK = "T1"  # point_target: the target of points whose frame_id names none
DWELLS = 9
RATE = 100.0  # Hz, published in real time (zero-stamped messages take the receive time)
DWELL_S = 0.25
STILLNESS = {"window": 0.1, "pose_still_tol_position": 4e-5,
             "pose_still_tol_orientation": 4e-4}


def with_targets(model: Model) -> Model:
    return replace(model, targets=tuple(
        Target(name, np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]))
        for i, name in enumerate(TARGETS)))


def dwell_plan(k: int, points: bool) -> tuple[bool, str | None, int]:
    """(zero stamps?, frame_id, true target) of dwell ``k``."""
    zero = k % 2 == 1
    if not points:
        return zero, None, 0
    if k % 3 == 2:  # a frame that names no target: the point_target rule gives T1
        return zero, "tracker", TARGETS.index(FALLBACK)
    return zero, TARGETS[k % 3], k % 3


def publish_bad(joints, tracker, truth: Model, theta: np.ndarray, stamp: float,
                points: bool) -> None:
    """Messages the session rejects: nan, missing joint, a joint named twice, length
    mismatch, late and future stamps, bad tracker readings (and a pose in another
    frame)."""
    names = list(truth.joint_names)
    for msg in (joint_state_msg(stamp, names, [math.nan, *theta[1:]]),
                joint_state_msg(stamp, names[:-1], theta[:-1]),
                joint_state_msg(stamp, [*names, names[0]], [*theta, 0.1]),
                joint_state_msg(stamp, names, theta[:-1]),
                joint_state_msg(stamp - 100.0, names, theta),
                joint_state_msg(stamp + 3600.0, names, theta)):
        joints.publish(msg)
    if points:
        tracker.publish(point_stamped_msg(stamp, TARGETS[0], np.array([math.nan, 0, 0])))
        tracker.publish(point_stamped_msg(stamp + 3600.0, TARGETS[0], np.zeros(3)))
    else:
        bad = pose_stamped_msg(stamp, "tracker", np.eye(4))
        bad.pose.orientation.w = 1.5  # unnormalised quaternion
        tracker.publish(bad)
        tracker.publish(pose_stamped_msg(stamp + 3600.0, "tracker", np.eye(4)))
        tracker.publish(pose_stamped_msg(stamp, "camera", np.eye(4)))


def publish_session(client: RosClient, joints, tracker, truth: Model, thetas: np.ndarray,
                    points: bool) -> None:
    chain = Chain.from_model(truth)
    names, count = truth.joint_names, round(DWELL_S * RATE)
    for k, theta in enumerate(thetas):
        zero, frame, target = dwell_plan(k, points)
        if points:
            x = target_point_si(chain, truth, theta, target)
        else:
            g = tool_pose_si(chain, truth, theta)
        t0 = time.monotonic()
        for i in range(count):
            stamp = 0.0 if zero else time.time()
            joints.publish(joint_state_msg(stamp, names, theta))
            tracker.publish(point_stamped_msg(stamp, frame, x) if points
                            else pose_stamped_msg(stamp, "tracker", g))
            time.sleep(max(0.0, t0 + (i + 1) / RATE - time.monotonic()))
        publish_bad(joints, tracker, truth, theta, time.time(), points)
        client.spin_for(0.05)


def counts(status: CalibrationStatus) -> tuple[int, int, dict[str, int]]:
    return (status.joint_states, status.poses,
            dict(zip(status.rejected_reasons, status.rejected_counts, strict=True)))


def settled(client: RosClient, statuses: list[CalibrationStatus], timeout: float) -> bool:
    """Wait until the node's counters stop changing for a second (nothing in flight)."""
    deadline = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        client.spin_for(0.2)
        now = counts(statuses[-1]) if statuses else None
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since > 1.0:
            return True
    return False


def through_csv(path: Path, samples: Samples, model: Model, points: bool) -> Samples:
    """The replay's samples written and read like the node's log (same precision)."""
    if points:
        write_points_csv(path, samples, model.length_unit, list(TARGETS))
        return read_samples_csv(path, model.joint_names, length_unit=model.length_unit,
                                target_names=TARGETS)
    write_samples_csv(path, samples, model.length_unit)
    return read_samples_csv(path, model.joint_names, length_unit=model.length_unit)


@pytest.mark.parametrize("mode", ["poses", "points"])
def test_node_and_replay_of_its_bag_capture_the_same_samples(tmp_path: Path,
                                                             mode: str) -> None:
    points = mode == "points"
    nominal_path, truth_path = CONFIG / "nominal.yaml", CONFIG / "strict.yaml"
    if points:
        nominal_path, truth_path = tmp_path / "nominal.yaml", tmp_path / "truth.yaml"
        save_model(nominal_path, with_targets(load_model(CONFIG / "nominal.yaml")))
        save_model(truth_path, with_targets(load_model(CONFIG / "strict.yaml")))
    nominal, truth = load_model(nominal_path), load_model(truth_path)
    domain, bag, log = domain_id(), tmp_path / "bag", tmp_path / "session" / "samples.csv"
    tracker_topic = "/tracker/point" if points else "/tracker/pose"
    params = [f"model:={nominal_path}", f"sample_log:={log}", f"record_bag:={bag}",
              "status_period:=0.2", "next_pose_candidates:=0",
              *(f"{k}:={v}" for k, v in STILLNESS.items())]
    if points:
        params += [f"point_topic:={tracker_topic}", f"point_target:={FALLBACK}"]
    node = NodeProcess([script("calibration_node"), "--ros-args",
                        *[x for p in params for x in ("-p", p)]],
                       ros_environment(domain, tmp_path / "ros_log"), tmp_path / "node.log")
    client = RosClient(f"test_policy_{mode}", domain)
    statuses: list[CalibrationStatus] = []
    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    statuses.append, 10)
    joints = client.node.create_publisher(JointState, "/joint_states", 10)
    tracker = client.node.create_publisher(PointStamped if points else PoseStamped,
                                           tracker_topic, 10)
    thetas = random_theta(truth, DWELLS, np.random.default_rng(31))
    try:
        wait_until_received(client, lambda: statuses[-1] if statuses else None, joints,
                            tracker, truth, timeout=30)
        publish_session(client, joints, tracker, truth, thetas, points)
        assert settled(client, statuses, 60), node.output()[-3000:]
        live_joints, live_poses, live_rejected = counts(statuses[-1])
    finally:
        client.close()
        code = node.stop(grace=10)  # the recorder finishes the bag on shutdown
        shm_clean()
    assert code == 0, node.output()[-3000:]
    targets = TARGETS if points else None
    live = read_samples_csv(log, nominal.joint_names, length_unit="mm", target_names=targets)

    config = SessionConfig.for_model(nominal, **STILLNESS)  # type: ignore[arg-type]
    out = replay_bag(bag, nominal, pose_topic=tracker_topic, config=config,
                     point_target=FALLBACK if points else None)
    replayed = through_csv(tmp_path / "replayed.csv", out.samples, nominal, points)
    status = out.session.status()

    # identical samples and identical counts
    assert len(replayed) == len(live)
    np.testing.assert_array_equal(replayed.theta, live.theta)
    np.testing.assert_array_equal(replayed.poses, live.poses)
    np.testing.assert_array_equal(replayed.stamps, live.stamps)
    if points:
        np.testing.assert_array_equal(replayed.markers, live.markers)
    assert (status.joint_states, status.poses) == (live_joints, live_poses)
    assert {k: status.rejected[k] for k in REJECTION_REASONS} == live_rejected

    # ... of a stream that exercised each rule
    for reason in ("nan", "missing_joint", "duplicate_joint", "length_mismatch",
                   "out_of_order", "future_stamp"):
        assert live_rejected[reason] > 0, live_rejected
    assert (live_rejected["wrong_frame"] > 0) is not points
    assert live_rejected["unnormalised_quaternion" if not points else "nan"] > 0
    assert out.stats.log_time_stamps > 0  # zero header stamps fell back on the receive time
    dwell_of = [int(np.argmin(np.abs(thetas - t).max(axis=1))) for t in live.theta]
    assert np.allclose(live.theta, thetas[dwell_of], rtol=0, atol=1e-12)
    plans = [dwell_plan(k, points) for k in dwell_of]
    assert any(zero for zero, _, _ in plans) and not all(zero for zero, _, _ in plans)
    if points:
        assert [target for _, _, target in plans] == list(live.markers)
        assert any(frame == "tracker" for _, frame, _ in plans)  # the point_target rule
