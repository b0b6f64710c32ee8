"""sim_robot: a seeded dwell/move trajectory, and its JointState / PoseStamped streams.

The live part runs the console script at 1 kHz / 250 Hz and checks rates, frame,
topic names, the tracker stamp offset, and that each tool pose is the true model's
forward kinematics of the joint state plus noise of the configured size (SI).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, RosClient, ros_environment, script, shm_clean
from sensor_msgs.msg import JointState

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.io.model_yaml import load_model
from poe_calibration.ros.conversions import pose_to_matrix, stamp_to_seconds
from poe_calibration.ros.sim_robot import Trajectory

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config"
TRUTH = load_model(CONFIG / "paper_6dof" / "strict.yaml")


def test_trajectory_is_seeded_and_dwells_within_limits():
    a = Trajectory(TRUTH, seed=5, dwell=0.5, move_time=0.3)
    b = Trajectory(TRUTH, seed=5, dwell=0.5, move_time=0.3)
    c = Trajectory(TRUTH, seed=6, dwell=0.5, move_time=0.3)
    times = np.linspace(0, 8, 801)
    path_a = np.array([a.theta_at(t) for t in times])
    assert np.array_equal(path_a, np.array([b.theta_at(t) for t in times]))
    assert not np.allclose(path_a, np.array([c.theta_at(t) for t in times]))
    lo = np.array([j.limits[0] for j in TRUTH.joints])
    hi = np.array([j.limits[1] for j in TRUTH.joints])
    assert (path_a >= lo - 1e-12).all() and (path_a <= hi + 1e-12).all()
    assert np.array_equal(a.theta_at(0.1), a.target(0)) and a.still_at(0.1)
    assert np.array_equal(a.theta_at(0.8 + 0.2), a.target(1)) and not a.still_at(0.7)
    # continuous at the end of a move
    assert np.allclose(a.theta_at(1.6 - 1e-9), a.target(2), atol=1e-6)


def test_prismatic_scara_trajectory_stays_in_limits():
    scara = load_model(CONFIG / "paper_scara" / "strict.yaml")
    traj = Trajectory(scara, seed=1, dwell=0.2, move_time=0.2)
    path = np.array([traj.theta_at(t) for t in np.linspace(0, 4, 101)])
    lo = np.array([j.limits[0] for j in scara.joints])
    hi = np.array([j.limits[1] for j in scara.joints])
    assert (path >= lo - 1e-9).all() and (path <= hi + 1e-9).all()


@pytest.fixture
def streams(tmp_path, monkeypatch):
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, env[key])
    client = RosClient("test_sim_client", DOMAIN_ID)
    joints: list[JointState] = []
    poses: list[PoseStamped] = []
    client.node.create_subscription(JointState, "/robot/joint_states", joints.append, 1000)
    client.node.create_subscription(PoseStamped, "/lab/tool", poses.append, 1000)
    sim = NodeProcess([script("sim_robot"), "--ros-args",
                       "-p", f"model:={CONFIG / 'paper_6dof' / 'strict.yaml'}",
                       "-p", "joint_state_topic:=/robot/joint_states",
                       "-p", "pose_topic:=/lab/tool", "-p", "frame_id:=lab",
                       "-p", "joint_rate:=1000.0", "-p", "pose_rate:=250.0",
                       "-p", "noise_position:=0.0001", "-p", "noise_orientation:=0.001",
                       "-p", "dwell:=0.5", "-p", "move_time:=0.3", "-p", "seed:=3",
                       "-p", "time_offset:=0.02"], env, tmp_path / "sim.log")
    try:
        assert client.spin_until(lambda: joints and poses, GUARD), sim.output()
        yield client, joints, poses, sim
    finally:
        client.close()
        sim.stop()
        shm_clean()


def test_streams_rates_frame_offset_and_noise(streams):
    client, joints, poses, sim = streams
    joints.clear()
    poses.clear()

    def span(msgs: list) -> float:
        """Seconds of the simulator's clock the messages received so far cover."""
        return (stamp_to_seconds(msgs[-1].header.stamp) - stamp_to_seconds(msgs[0].header.stamp)
                if len(msgs) > 1 else 0.0)

    # 2 s of the simulator's stamps and the nominal count in them, however long this
    # process takes to receive them (a busy machine delays messages, never the grid)
    assert client.spin_until(lambda: span(joints) > 2.0 and span(poses) > 2.0
                             and len(joints) > 1700 and len(poses) > 425, GUARD)
    assert sim.alive()

    def on_grid(msgs: list, rate: float) -> None:
        """Stamps advance in whole periods of ``rate``, one period between most."""
        gaps = np.diff([stamp_to_seconds(m.header.stamp) for m in msgs]) * rate
        assert (gaps > 0.5).all(), "stamps out of order or repeated"
        assert np.abs(gaps - np.round(gaps)).max() < 2e-6 * rate, "stamps off the tick grid"
        assert np.median(gaps) == pytest.approx(1.0, abs=1e-3), f"not at {rate:g} Hz"

    on_grid(joints, 1000.0)
    on_grid(poses, 250.0)
    assert {p.header.frame_id for p in poses} == {"lab"}
    assert list(joints[0].name) == list(TRUTH.joint_names)

    j_stamps = np.array([stamp_to_seconds(m.header.stamp) for m in joints])
    j_theta = np.array([m.position for m in joints])
    chain = Chain.from_model(TRUTH)
    # the tracker's stamps are the joint clock's plus time_offset (0.02 s): back on the
    # joint clock each lies on its 1 kHz tick grid (whether or not that tick's joint
    # state was published: a busy simulator skips ticks)
    back = np.array([stamp_to_seconds(m.header.stamp) for m in poses]) - 0.02
    ticks = (back - j_stamps[0]) * 1000.0
    assert np.abs(ticks - np.round(ticks)).max() < 2e-3, \
        "tracker stamps are not the joint clock + time_offset"
    dp, dw = [], []
    for msg, t in zip(poses, back, strict=True):
        i = int(np.argmin(np.abs(j_stamps - t)))
        if 0 < i < len(joints) - 1 and np.array_equal(j_theta[i - 1], j_theta[i + 1]):
            g = chain.forward(j_theta[i][None])[0]  # still: the pose is this joint state's
            g[:3, 3] *= 1e-3
            meas = pose_to_matrix(msg.pose)
            dp.append(meas[:3, 3] - g[:3, 3])
            rel = meas[:3, :3] @ g[:3, :3].T
            dw.append(0.5 * np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0],
                                      rel[1, 0] - rel[0, 1]]))
    assert len(dp) > 150
    dp, dw = np.array(dp), np.array(dw)
    assert np.abs(dp.mean(axis=0)).max() < 3e-5
    assert 0.75e-4 < dp.std() < 1.25e-4
    assert 0.75e-3 < dw.std() < 1.25e-3


def planned_poses(tmp_path: Path) -> tuple[Path, np.ndarray]:
    """A POSES.csv written by `poe-calibrate plan` for the nominal 6-DoF model."""
    import subprocess

    out = tmp_path / "poses.csv"
    proc = subprocess.run([script("poe-calibrate"), "plan",
                           str(CONFIG / "paper_6dof" / "nominal.yaml"), "--count", "6",
                           "--candidates", "200", "--output", str(out)],
                          capture_output=True, text=True, timeout=GUARD)
    assert proc.returncode == 0, proc.stderr
    return out, np.loadtxt(out, delimiter=",", skiprows=1)


def test_trajectory_follows_planned_poses_in_order(tmp_path):
    from poe_calibration.io.poses_csv import read_poses_csv

    path, rows = planned_poses(tmp_path)
    planned = read_poses_csv(path, TRUTH.joint_names)
    assert np.array_equal(planned, rows)
    traj = Trajectory(TRUTH, seed=0, dwell=0.5, move_time=0.3, planned=planned)
    for k in range(8):  # in file order, then from the first again
        assert np.array_equal(traj.theta_at(k * 0.8 + 0.25), rows[k % len(rows)])
    assert np.allclose(traj.theta_at(0.8 - 1e-9), rows[1], atol=1e-6)


def test_planned_poses_live_and_a_bad_file_refused(tmp_path):
    """sim_robot -p poses:=POSES.csv dwells at the planned rows in order (the joint
    states it publishes); a POSES.csv of other joints ends it with exit 2, naming
    the parameter and the file."""
    path, rows = planned_poses(tmp_path)
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    client = RosClient("test_sim_planned", DOMAIN_ID)
    joints: list[JointState] = []
    client.node.create_subscription(JointState, "/joint_states", joints.append, 1000)
    sim = NodeProcess([script("sim_robot"), "--ros-args",
                       "-p", f"model:={CONFIG / 'paper_6dof' / 'strict.yaml'}",
                       "-p", f"poses:={path}", "-p", "joint_rate:=200.0",
                       "-p", "dwell:=0.3", "-p", "move_time:=0.1"], env, tmp_path / "sim.log")
    try:
        def dwells() -> list[np.ndarray]:
            seen: list[np.ndarray] = []
            for msg in list(joints):
                pos = np.array(msg.position)
                if any(np.array_equal(pos, r) for r in rows) and not (
                        seen and np.array_equal(seen[-1], pos)):
                    seen.append(pos)
            return seen

        assert client.spin_until(lambda: len(dwells()) >= 4, GUARD), sim.output()
        seen = dwells()
        start = next(i for i, r in enumerate(rows) if np.array_equal(r, seen[0]))
        for k, pos in enumerate(seen):
            assert np.array_equal(pos, rows[(start + k) % len(rows)])
    finally:
        client.close()
        sim.stop()
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n0,0\n")
    sim = NodeProcess([script("sim_robot"), "--ros-args",
                       "-p", f"model:={CONFIG / 'paper_6dof' / 'strict.yaml'}",
                       "-p", f"poses:={bad}"], env, tmp_path / "bad.log")
    try:
        assert sim.wait(timeout=GUARD) == 2
        assert "parameter 'poses'" in sim.output() and str(bad) in sim.output()
    finally:
        sim.stop()
        shm_clean()
