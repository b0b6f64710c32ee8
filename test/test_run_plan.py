"""A whole driven session: ``~/run_plan`` of calibration_node drives sim_robot's
FollowJointTrajectory server through 24 planned and 6 verification poses of the
paper's 6-DoF robot (the first 30 of its bundled plan); the real ``ros2 action`` tools
list and describe the actions.

The truth is the simulated true robot (config/paper_6dof/strict.yaml): the verification
error of the calibrated model is compared with the true model's own error on the same
measured verification poses (the oracle: the tracker noise alone). A cancel halfway
must lose no sample, and a second goal resumes with the poses not yet held.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_domain import domain_id
from ros_rig import (
    GUARD,
    NEEDS_ROS2,
    NodeProcess,
    Ros2,
    RosClient,
    ros_environment,
    script,
    shm_clean,
)

from poe_calibration.core.analysis.metrics import evaluate
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import read_poses_csv, write_poses_csv
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.node import SAME_POSE  # the node's match of a sample to a pose

pytestmark = NEEDS_ROS2

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
NOMINAL = load_model(CONFIG / "nominal.yaml")
PLAN = read_poses_csv(CONFIG / "poses_50.csv", TRUTH.joint_names)[:30]
VERIFY = 6  # verification poses of the plan
ACTION = "/poe_calibration/run_plan"
TYPE = "poe_calibration_msgs/action/RunPlan"
STOP_ERROR = 0.003  # rad
POSES_PAUSED = 8  # of the run the lost tracker pauses


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    """sim_robot (driven) and calibration_node, and a client that counts samples."""
    work = tmp_path_factory.mktemp("run_plan")
    with (work / "plan.csv").open("w") as stream:
        write_poses_csv(stream, TRUTH.joint_names, PLAN)
    env = ros_environment(DOMAIN_ID, work / "ros_log")
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    sim = NodeProcess([script("sim_robot"), "--ros-args", "-p", f"model:={CONFIG / 'strict.yaml'}",
                       "-p", "motion:=trajectory", "-p", "joint_rate:=200.0",
                       "-p", "pose_rate:=100.0", "-p", "noise_position:=2e-05",
                       "-p", "noise_orientation:=0.0002",
                       # an arm that stops 3 mrad past each goal, as real ones stop short
                       "-p", f"stop_error:={STOP_ERROR}"], env, work / "sim.log")
    node = NodeProcess([script("calibration_node"), "--ros-args",
                        "-p", f"model:={CONFIG / 'nominal.yaml'}",
                        "-p", f"sample_log:={work / 'session' / 'samples.csv'}",
                        "-p", "window:=0.25", "-p", "sigma_position:=2e-05",
                        "-p", "sigma_orientation:=0.0002", "-p", "max_joint_speed:=3.0",
                        "-p", "min_move_time:=0.3", "-p", "status_period:=0.2",
                        # goals may name the plans the tests write here
                        "-p", f"plan_folder:={work}"],
                       env, work / "node.log")
    client = RosClient("test_run_plan_client", DOMAIN_ID)
    from poe_calibration_msgs.msg import CalibrationStatus

    client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                    client.statuses.append, 10)
    client.ros2 = Ros2(env, work)
    client.work = work
    client.processes = (sim, node)
    try:
        assert client.spin_until(lambda: client.statuses and client.statuses[-1].poses > 0,
                                 GUARD), node.output() + sim.output()
        yield client
    finally:
        client.close()
        client.ros2.stop_daemon()
        for proc in (node, sim):
            proc.stop()
        for key, value in saved.items():
            os.environ.pop(key, None) if value is None else os.environ.__setitem__(key, value)
        shm_clean()


def test_action_list_and_info(rig) -> None:
    listed = rig.ros2.until(("action", "list", "-t"), lambda o: ACTION in o)
    assert f"{ACTION} [{TYPE}]" in listed, listed
    assert ("/joint_trajectory_controller/follow_joint_trajectory "
            "[control_msgs/action/FollowJointTrajectory]") in listed, listed
    # a ros2 daemon left by an earlier test in this domain can hold a stale graph (a
    # node of this name it still lists, or none): start from a fresh one, then wait for
    # the one server
    rig.ros2("daemon", "stop")
    info = rig.ros2.until(("action", "info", ACTION),
                          lambda o: "/poe_calibration" in o and "Action servers: 1" in o)
    assert "Action servers: 1" in info and "/poe_calibration" in info, info
    # the daemon learns each endpoint on its own: wait for the client side too
    jtc = rig.ros2.until(("action", "info", "/joint_trajectory_controller/follow_joint_trajectory"),
                         _client_and_server)
    assert _client_and_server(jtc), jtc


def _client_and_server(info: str) -> bool:
    """Whether ``ros2 action info`` of the trajectory action lists our node as its
    client and sim_robot as its server."""
    clients, _, servers = info.partition("Action servers:")
    return "/poe_calibration" in clients and "/sim_robot" in servers


def _samples(rig) -> int:
    return rig.statuses[-1].samples if rig.statuses else 0


def _planned(samples) -> np.ndarray:
    """(samples, planned poses): which sample measured which planned pose."""
    return np.max(np.abs(samples.theta[:, None, :] - PLAN[None]), axis=2) < SAME_POSE


def _goal(rig) -> Any:
    from poe_calibration_msgs.action import RunPlan

    return RunPlan.Goal(poses_file=str(rig.work / "plan.csv"), verification_count=VERIFY,
                        identify=True)


def _send(rig, client, goal) -> tuple[Any, list]:
    """``goal`` sent and accepted: (its goal handle, the feedback it sends, as it comes)."""
    feedback: list = []
    handle = rig.send_goal(client, goal, lambda m: feedback.append(m.feedback))
    assert handle.accepted
    return handle, feedback


def test_driven_session_cancel_resume_and_verification(rig) -> None:
    """Through a long-lived action client (the ``ros2`` CLI's part is the launch and
    README tests'): each request from a fresh CLI process is a new DDS participant,
    whose first answers Fast DDS can drop on a busy machine."""
    from action_msgs.msg import GoalStatus
    from poe_calibration_msgs.action import RunPlan

    client = rig.action_client(RunPlan, ACTION)
    first, fed = _send(rig, client, _goal(rig))
    # cancel halfway through the calibration poses
    half = (len(PLAN) - VERIFY) // 2
    assert rig.spin_until(lambda: _samples(rig) >= half, 300), rig.processes[1].output()
    canceling = first.cancel_goal_async()
    assert rig.spin_until(canceling.done, GUARD) and canceling.result().goals_canceling
    ended = rig.goal_end(first, GUARD, rig.processes[1])
    states = [f.state for f in fed]
    assert "moving" in states and "captured" in states, states
    assert ended.status == GoalStatus.STATUS_CANCELED, ended
    assert ended.result.message == "canceled: every sample is kept", ended.result
    at_cancel = _samples(rig)
    rig.spin_for(2.0)
    kept = _samples(rig)
    assert kept >= at_cancel >= half
    logged = read_samples_csv(rig.work / "session" / "samples.csv", TRUTH.joint_names)
    assert len(logged) == kept  # every sample captured is in the log
    # the arm also holds still before the first move and where the cancel stopped it:
    # those samples are measurements too, of no planned pose, or, when the cancel came
    # as the arm left a pose, within SAME_POSE of the pose just held
    near = _planned(logged)
    planned = near.any(axis=0).sum()  # the planned poses held
    stops = near.any(axis=1).sum() - planned  # samples of a stop near a held pose
    assert kept - 2 <= planned + stops <= kept and stops <= 1, near.sum(axis=0)

    # the second goal resumes with the poses not held yet
    second, fed = _send(rig, client, _goal(rig))
    done = rig.goal_end(second, 600, rig.processes[1])
    result = done.result
    assert done.status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert result.success, result
    counts = [f.pose_count for f in fed]
    assert counts and counts[0] == len(PLAN) - planned, (planned, counts[:3])
    # every pose of the plan captured or skipped, with a reason
    assert planned + result.captured + result.skipped == len(PLAN), result
    assert len(result.skipped_reasons) == result.skipped
    assert all(result.skipped_reasons), result
    assert result.verification_samples + result.skipped >= VERIFY, result

    # the truth: the true robot's own error on the measured verification poses
    held = read_samples_csv(rig.work / "session" / "samples.csv", TRUTH.joint_names)
    assert len(held) == result.samples
    near = _planned(held)
    assert near.any(axis=0).sum() == len(PLAN) - result.skipped
    assert near.sum() == len(PLAN) - result.skipped + stops  # each captured once
    # a verification pose's sample: the newest near it (the node's rule)
    verify = [int((k + 0.5) * len(PLAN) / VERIFY) for k in range(VERIFY)]
    ver = held.subset(np.array([np.flatnonzero(near[:, v]).max() for v in verify
                                if near[:, v].any()], dtype=int))
    oracle = evaluate(TRUTH, ver).rms_position * TRUTH.metres_per_unit
    nominal = evaluate(NOMINAL, ver).rms_position * TRUTH.metres_per_unit
    after = result.verification_rms_position_after
    assert result.verification_rms_position_before == pytest.approx(nominal, rel=1e-6)
    assert after < 1.5 * oracle + 5e-6, (after, oracle)
    assert nominal > 20 * after, (nominal, after)
    assert result.calibration_rms_position_after < 1.5 * oracle + 5e-6, result


def _xyz(p: dict) -> np.ndarray:
    return np.array([p["x"], p["y"], p["z"]])


def test_markers_and_tf_static_show_the_calibration(rig) -> None:
    """After the session: ~/markers and /tf_static, echoed by ``ros2 topic echo``
    (latched: a late subscriber gets them), against the true model."""
    held = read_samples_csv(rig.work / "session" / "samples.csv", TRUTH.joint_names)
    if not (rig.work / "session" / "RESULT.yaml").is_file():
        pytest.skip("needs the driven session of the test before")
    markers = rig.ros2.echo_once("/poe_calibration/markers")["markers"]
    by_ns = {}
    for m in markers:
        by_ns.setdefault(m["ns"], []).append(m)
    assert {"measured", "nominal", "calibrated", "errors", "axes_nominal",
            "axes_calibrated"} <= set(by_ns), sorted(by_ns)
    assert all(m["header"]["frame_id"] == "tracker" for m in markers if m["ns"])
    measured = np.array([_xyz(p) for p in by_ns["measured"][0]["points"]])
    calibrated = np.array([_xyz(p) for p in by_ns["calibrated"][0]["points"]])
    nominal = np.array([_xyz(p) for p in by_ns["nominal"][0]["points"]])
    assert len(measured) == len(held)
    np.testing.assert_allclose(measured, held.poses[:, :3, 3] * TRUTH.metres_per_unit,
                               atol=1e-9)
    assert np.max(np.linalg.norm(calibrated - measured, axis=1)) < 1e-4  # m
    assert np.median(np.linalg.norm(nominal - measured, axis=1)) > 1e-2
    lines = by_ns["errors"][0]
    assert len(lines["points"]) == 2 * len(held) == len(lines["colors"])
    # the calibrated joint axes point along the true robot's
    for arrow, joint in zip(sorted(by_ns["axes_calibrated"], key=lambda m: m["id"]),
                            TRUTH.joints, strict=True):
        a, b = (_xyz(p) for p in arrow["points"])
        direction = (b - a) / np.linalg.norm(b - a)
        assert np.degrees(np.arccos(min(1.0, direction @ joint.twist[3:]))) < 0.01
    # /tf_static: the frames X, Y of g(θ) ≈ X g_nom(θ) Y, as the true robot has them
    tf = rig.ros2.echo_once("/tf_static")["transforms"]
    frames = {(t["header"]["frame_id"], t["child_frame_id"]): t["transform"] for t in tf}
    assert set(frames) == {("tracker", "base_link"), ("tool0", "tool0_calibrated")}, frames
    from poe_calibration.core.measurement.frames import closed_form
    from poe_calibration.core.model.kinematics import Chain
    from poe_calibration.core.spatial import se3

    true_x, true_y = closed_form(Chain.from_model(NOMINAL).forward(held.theta),
                                 Chain.from_model(TRUTH).forward(held.theta))
    for key, truth in ((("tracker", "base_link"), true_x), (("tool0", "tool0_calibrated"), true_y)):
        t = frames[key]
        r = t["rotation"]
        rot = se3.rotation_from_quaternion([r["x"], r["y"], r["z"], r["w"]])
        assert se3.rotation_angle(rot.T @ truth[:3, :3]) < 1e-4, key
        np.testing.assert_allclose(_xyz(t["translation"]),
                                   truth[:3, 3] * TRUTH.metres_per_unit, atol=5e-5)


def test_a_lost_tracker_pauses_the_run_instead_of_capturing(rig) -> None:
    """The tracker goes silent (sim_robot's tracker_on, set with ``ros2 param set``)
    while the run drives: it pauses with the reason, captures nothing meanwhile, and
    goes on once the tracker is back."""
    from poe_calibration_msgs.action import RunPlan

    from poe_calibration.core.model.model import random_theta
    poses = rig.work / "pause.csv"
    with poses.open("w") as stream:
        write_poses_csv(stream, TRUTH.joint_names,
                        # enough poses that the run still drives when the tracker goes
                        # off (`ros2 param set` takes seconds on a busy machine)
                        random_theta(TRUTH, POSES_PAUSED, np.random.default_rng(77)))
    client = rig.action_client(RunPlan, ACTION)
    sent, fed = _send(rig, client, RunPlan.Goal(poses_file=str(poses), identify=False))

    def states() -> list[str]:
        return [f.state for f in fed]

    assert rig.spin_until(lambda: "moving" in states(), GUARD), states()
    second = rig.send_goal(client, RunPlan.Goal(poses_file=str(poses)))
    assert not second.accepted  # one run at a time
    off = rig.ros2.request("param", "set", "/sim_robot", "tracker_on", "false")
    assert "Set parameter successful" in off.stdout, off
    silent_from = time.time()  # sim_robot publishes no pose after the set returned
    assert rig.spin_until(lambda: any(s.startswith("paused: no tracker") for s in states()),
                          GUARD), states()
    # a dwell measured before the tracker went silent may still become a sample (and the
    # status report it) just after the pause: let it land, then nothing more may come
    rig.spin_for(1.0)
    paused_at = _samples(rig)
    rig.spin_for(3.0)
    assert _samples(rig) == paused_at  # nothing captured while the tracker is silent
    logged = read_samples_csv(rig.work / "session" / "samples.csv", TRUTH.joint_names)
    assert np.all(logged.stamps <= silent_from), logged.stamps[-3:] - silent_from
    assert states()[-1].startswith("paused: no tracker"), states()[-5:]
    on = rig.ros2.request("param", "set", "/sim_robot", "tracker_on", "true")
    assert "Set parameter successful" in on.stdout, on
    result = rig.goal_end(sent, 120, rig.processes[1]).result
    assert result.success and result.captured == POSES_PAUSED and result.skipped == 0, result
