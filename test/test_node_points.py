"""calibration_node in point mode: laser-tracker targets as geometry_msgs/PointStamped.

The nominal model is the paper's 6-DoF robot with 3 targets on the tool; the truth is
the strict robot with the same targets shifted by 0.4 mm. The test's own publisher
sends still dwells (one target per dwell, the target named in header.frame_id, SI,
noise 1 µm per reading); the node identifies the kinematics and the targets, which
must predict the true target positions to micrometres. A second test runs
``sim_robot`` in ``targets`` mode against the node.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped
from poe_calibration_msgs.msg import CalibrationStatus
from poe_calibration_msgs.srv import Identify
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    NodeProcess,
    RosClient,
    feed_dwells,
    publish_point_dwell,
    ros_environment,
    script,
    shm_clean,
    wait_until_received,
)
from sensor_msgs.msg import JointState

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target, random_theta
from poe_calibration.io.bags import open_bag
from poe_calibration.io.model_yaml import load_model, save_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.conversions import model_in_metres, msg_to_model, point_stamped_msg

CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
SIGMA_P = 1e-6  # m per reading
DWELLS = 60
TARGETS = ("T0", "T1", "T2")


def with_targets(model: Model, shift: float = 0.0) -> Model:
    targets = tuple(Target(name, np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]) + shift)
                    for i, name in enumerate(TARGETS))
    return replace(model, targets=targets)


def models(tmp: Path) -> tuple[Path, Path]:
    nominal, truth = tmp / "nominal_targets.yaml", tmp / "truth_targets.yaml"
    save_model(nominal, with_targets(load_model(CONFIG / "nominal.yaml")))
    save_model(truth, with_targets(load_model(CONFIG / "strict.yaml"), shift=0.4))
    return nominal, truth


def start_node(tmp: Path, domain: int, nominal: Path, *params: str) -> NodeProcess:
    args = [script("calibration_node"), "--ros-args", "-p", f"model:={nominal}",
            "-p", f"sample_log:={tmp / 'session' / 'samples.csv'}",
            "-p", "point_topic:=/tracker/point", "-p", "status_period:=0.2"]
    for p in params:
        args += ["-p", p]
    return NodeProcess(args, ros_environment(domain, tmp / "ros_log"), tmp / "node.log")


def rejected(status: CalibrationStatus) -> dict[str, int]:
    return dict(zip(status.rejected_reasons, status.rejected_counts, strict=True))


def point_error_si(model_si: Model, truth: Model, theta: np.ndarray) -> float:
    """Largest distance (m) between predicted and true target positions."""
    markers = np.arange(len(theta)) % len(TARGETS)
    got = Chain.from_model(model_si).points(theta, markers)[0]
    want = Chain.from_model(model_in_metres(truth)).points(theta, markers)[0]
    return float(np.linalg.norm(got - want, axis=1).max())


def test_targets_and_kinematics_are_identified_live(tmp_path: Path) -> None:
    domain = domain_id()
    nominal_path, truth_path = models(tmp_path)
    nominal, truth = load_model(nominal_path), load_model(truth_path)
    bag = tmp_path / "points_bag"
    node = start_node(tmp_path, domain, nominal_path, "window:=0.1",
                      "pose_still_tol_position:=2e-05", f"sigma_position:={SIGMA_P}",
                      f"record_bag:={bag}")
    client = RosClient("test_points_client", domain)
    statuses: list[CalibrationStatus] = []
    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    statuses.append, 10)
    joints = client.node.create_publisher(JointState, "/joint_states", 100)
    points = client.node.create_publisher(PointStamped, "/tracker/point", 100)
    try:
        stamp = wait_until_received(client, lambda: statuses[-1] if statuses else None,
                                    joints, points, truth, timeout=GUARD)
        # a point of no model target (and no point_target): counted, dropped, warned
        stamp = max(time.time(), stamp) + 0.01
        sent = 0
        while sent < 3 and not rejected(statuses[-1])["unknown_target"]:
            sent += 1  # best effort: sent again if it was lost on the way
            points.publish(point_stamped_msg(stamp, "nonsense", np.zeros(3)))
            client.spin_until(lambda: rejected(statuses[-1])["unknown_target"] >= 1, 5)
        assert 1 <= rejected(statuses[-1])["unknown_target"] <= sent

        rng = np.random.default_rng(11)
        thetas = random_theta(truth, DWELLS, np.random.default_rng(12))

        def dwell(k: int, start: float) -> float:
            return publish_point_dwell(joints, points, truth, thetas[k], k % len(TARGETS),
                                       start, sigma_p=SIGMA_P, rng=rng)

        feed_dwells(client, lambda: statuses[-1].samples, dwell, DWELLS, stamp)
        status = statuses[-1]
        assert status.samples == DWELLS
        assert status.rank == status.expected_rank and status.samples_needed == 0
        assert list(status.next_pose) == []  # candidates are full poses: not in point mode
        response = client.call(Identify, "/poe_calibration/identify",
                               Identify.Request(method="free"), timeout=30)
        assert response is not None and response.success, response and response.message
    finally:
        client.close()
        code = node.stop(grace=10)
        shm_clean()
    out = node.output()
    assert code == 0, out
    assert "unknown_target: the model's targets are T0, T1, T2" in out

    log = read_samples_csv(tmp_path / "session" / "samples.csv", nominal.joint_names,
                           length_unit="mm", target_names=TARGETS)
    assert log.position_only and len(log) == DWELLS
    np.testing.assert_array_equal(log.markers, np.arange(DWELLS) % len(TARGETS))
    np.testing.assert_allclose(log.theta, thetas, rtol=0, atol=1e-12)

    msg = response.model
    assert list(msg.target_names) == list(TARGETS) and msg.samples_used == DWELLS
    theta = np.vstack([np.zeros(nominal.n), random_theta(nominal, 300,
                                                         np.random.default_rng(13))])
    nominal_error = point_error_si(model_in_metres(nominal), truth, theta)
    live_error = point_error_si(msg_to_model(msg, nominal), truth, theta)
    assert nominal_error > 1e-3  # the nominal is millimetres off
    assert live_error < 2e-6, f"{live_error * 1e6:.3f} um"  # SI, from the message
    result = load_model(tmp_path / "session" / "RESULT.yaml")  # mm, with the targets
    assert [t.name for t in result.targets] == list(TARGETS)
    assert point_error_si(model_in_metres(result), truth, theta) < 2e-6

    with open_bag(bag) as (_, info):  # the raw PointStamped stream was recorded
        kinds = {t.name: t.msgtype for t in info.topics}
    assert kinds == {"/joint_states": "sensor_msgs/msg/JointState",
                     "/tracker/point": "geometry_msgs/msg/PointStamped"}


def test_sim_robot_targets_mode_feeds_the_node(tmp_path: Path) -> None:
    domain = domain_id()
    nominal_path, truth_path = models(tmp_path)
    truth = load_model(truth_path)
    env = ros_environment(domain, tmp_path / "ros_log")
    sim = NodeProcess([script("sim_robot"), "--ros-args", "-p", f"model:={truth_path}",
                       "-p", "mode:=targets", "-p", "dwell:=0.4", "-p", "move_time:=0.2",
                       "-p", "joint_rate:=200.0", "-p", "pose_rate:=100.0",
                       "-p", "noise_position:=2e-06", "-p", "seed:=3"], env,
                      tmp_path / "sim.log")
    node = start_node(tmp_path, domain, nominal_path, "window:=0.2",
                      "pose_still_tol_position:=4e-05")
    client = RosClient("test_sim_points_client", domain)
    statuses: list[CalibrationStatus] = []
    seen: list[PointStamped] = []
    joint_msgs: dict[tuple[int, int], JointState] = {}
    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    statuses.append, 10)
    client.node.create_subscription(PointStamped, "/tracker/point", seen.append, 100)
    client.node.create_subscription(
        JointState, "/joint_states",
        lambda m: joint_msgs.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec), m), 100)
    try:
        assert client.spin_until(lambda: len(seen) >= 200 and bool(statuses)
                                 and statuses[-1].samples >= 4, GUARD), \
            f"{statuses[-1].samples if statuses else None} samples:\n{node.output()[-2000:]}" \
            f"\n{sim.output()[-2000:]}"
    finally:
        client.close()
        node.stop()
        sim.stop()
        shm_clean()
    # each point seen during a dwell (the joints the same 10 ms before and after) is
    # the named target of the true robot at those joints
    chain = Chain.from_model(truth)
    names = [t.name for t in truth.targets]
    stamps = np.array([s + ns * 1e-9 for s, ns in joint_msgs])
    positions = np.array([m.position for m in joint_msgs.values()])
    checked = 0
    for msg in seen:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        near = np.abs(stamps - t) <= 0.01
        if not (near.any() and (stamps[near] < t).any() and (stamps[near] > t).any()):
            continue
        theta = positions[near]
        if np.ptp(theta, axis=0).max() > 0:
            continue  # moving
        marker = names.index(msg.header.frame_id)
        want = chain.points(theta[:1], np.array([marker]))[0][0] * 1e-3
        got = np.array([msg.point.x, msg.point.y, msg.point.z])
        assert np.linalg.norm(got - want) < 2e-5  # 10 sigma of the 2 um noise
        checked += 1
    assert checked >= 50
    assert {m.header.frame_id for m in seen} >= {"T0", "T1"}
    log = read_samples_csv(tmp_path / "session" / "samples.csv", truth.joint_names,
                           length_unit="mm", target_names=TARGETS)
    assert len(log) >= 4
    # each sample names the target the tracker followed around its stamp (the midpoint
    # of a still window, inside one dwell), whichever dwells a busy machine let through
    seen_stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in seen])
    named = 0
    for stamp, marker in zip(log.stamps, log.markers, strict=True):
        around = np.flatnonzero(np.abs(seen_stamps - stamp) <= 0.05)
        if around.size:  # this client may have missed messages the node got
            assert {seen[i].header.frame_id for i in around} == {names[marker]}, stamp
            named += 1
    assert named >= 3
    assert len(set(log.markers.tolist())) >= 2
    x = chain.points(log.theta, log.markers)[0]
    assert np.linalg.norm(log.positions - x, axis=1).max() < 5e-3  # mm
