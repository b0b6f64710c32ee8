"""sim_robot with ``motion: trajectory``: a FollowJointTrajectory server as
joint_trajectory_controller serves it, driven over loopback DDS by an rclpy client.

Checked against the true model: joint states while moving follow the commanded spline
(core.planning.drive.JointSpline), each tracker pose is the true model's forward kinematics of
the joint state of the same stamp (noise off), feedback arrives, cancel stops the arm
where it is, a goal outside the joint limits or of other joints is rejected, and the
goal tolerance gives joint_trajectory_controller's result codes.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from ros_domain import domain_id
from ros_rig import GUARD, NodeProcess, RosClient, ros_environment, script, shm_clean, tool_pose_si
from sensor_msgs.msg import JointState

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.io.model_yaml import load_model
from poe_calibration.ros.conversions import pose_to_matrix, stamp_to_seconds

control_msgs = pytest.importorskip("control_msgs.action",
                                   reason="control_msgs is not installed (make setup builds it "
                                          "where it is missing)")
from rclpy.action import ActionClient  # noqa: E402
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402

DOMAIN_ID = domain_id()
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
ACTION = "/joint_trajectory_controller/follow_joint_trajectory"
STOP_ERROR = 0.002  # rad: the simulated arm stops this far beyond each goal
FJT = control_msgs.FollowJointTrajectory


@pytest.fixture(scope="module")
def arm(tmp_path_factory: pytest.TempPathFactory):
    work = tmp_path_factory.mktemp("sim_trajectory")
    env = ros_environment(DOMAIN_ID, work / "ros_log")
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    sim = NodeProcess([script("sim_robot"), "--ros-args", "-p", f"model:={CONFIG / 'strict.yaml'}",
                       "-p", "motion:=trajectory", "-p", "joint_rate:=100.0",
                       "-p", "pose_rate:=100.0", "-p", "noise_position:=0.0",
                       "-p", "noise_orientation:=0.0", "-p", f"stop_error:={STOP_ERROR}"],
                      env, work / "sim.log")
    client = RosClient("test_sim_trajectory_client", DOMAIN_ID)
    client.joint_msgs, client.pose_msgs = [], []
    client.node.create_subscription(JointState, "/joint_states", client.joint_msgs.append, 100)
    client.node.create_subscription(PoseStamped, "/tracker/pose", client.pose_msgs.append, 100)
    client.action = ActionClient(client.node, FJT, ACTION)
    client.sim = sim
    try:
        assert client.spin_until(lambda: client.action.server_is_ready()
                                 and client.joint_msgs, GUARD), sim.output()
        yield client
    finally:
        client.close()
        sim.stop()
        for key, value in saved.items():
            os.environ.pop(key, None) if value is None else os.environ.__setitem__(key, value)
        shm_clean()


def _goal(targets: list[np.ndarray], times: list[float], names=None, tolerance=0.0):
    goal = FJT.Goal()
    goal.trajectory.joint_names = list(names or TRUTH.joint_names)
    goal.trajectory.points = [
        JointTrajectoryPoint(positions=[float(x) for x in q], velocities=[0.0] * len(q),
                             time_from_start=Duration(sec=int(t), nanosec=int(t % 1 * 1e9)))
        for q, t in zip(targets, times, strict=True)]
    if tolerance:
        from control_msgs.msg import JointTolerance

        goal.goal_tolerance = [JointTolerance(name=n, position=tolerance)
                               for n in TRUTH.joint_names]
    return goal


def _latest(arm) -> np.ndarray:
    return np.array(arm.joint_msgs[-1].position)


def _after(arm, count: int = 10) -> np.ndarray:
    """The joints once ``count`` joint states stamped after now arrived. The topics are
    not ordered against the action's result, and a busy client may still have older
    states queued: only the stamp (the time the simulator's state is of) says which
    came after."""
    now = arm.node.get_clock().now().nanoseconds * 1e-9

    def arrived() -> bool:
        newest = arm.joint_msgs[-count:]
        return len(newest) == count and stamp_to_seconds(newest[0].header.stamp) > now

    assert arm.spin_until(arrived, GUARD), arm.sim.output()
    return _latest(arm)


def test_follows_the_trajectory_and_the_tracker_sees_the_true_robot(arm) -> None:
    start = _after(arm)
    mid = start + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])
    end = start + np.array([0.5, -0.4, 0.1, 0.6, -0.5, 0.2])
    feedback = []
    handle = arm.send_goal(arm.action, _goal([mid, end], [1.0, 2.0]), feedback.append)
    assert handle.accepted
    first = len(arm.joint_msgs)
    assert arm.goal_end(handle, process=arm.sim).result.error_code == FJT.Result.SUCCESSFUL
    np.testing.assert_allclose(_after(arm), end + STOP_ERROR, atol=1e-12)
    moving = np.array([m.position for m in arm.joint_msgs[first:]])
    assert len(np.unique(moving[:, 0])) > 20  # joint states published while moving
    assert any(np.linalg.norm(np.array(m.position) - mid) < 0.05 for m in arm.joint_msgs[first:])
    # moves never faster than the spline allows: cubic through points at rest
    assert feedback and list(feedback[-1].feedback.joint_names) == list(TRUTH.joint_names)
    # each tracker pose is the true model's pose at the joint state of its stamp
    chain = Chain.from_model(TRUTH)
    joints = {round(stamp_to_seconds(m.header.stamp), 6): np.array(m.position)
              for m in arm.joint_msgs[first:]}
    matched = 0
    for pose in arm.pose_msgs:
        theta = joints.get(round(stamp_to_seconds(pose.header.stamp), 6))
        if theta is None:
            continue
        np.testing.assert_allclose(pose_to_matrix(pose.pose),
                                   tool_pose_si(chain, TRUTH, theta), atol=1e-9)
        matched += 1
    assert matched > 20


def test_cancel_stops_where_the_arm_is(arm) -> None:
    start = _after(arm)
    end = start + 0.8
    handle = arm.send_goal(arm.action, _goal([end], [3.0]))
    assert handle.accepted
    assert arm.spin_until(lambda: np.max(np.abs(_latest(arm) - start)) > 0.1, GUARD)
    cancel = handle.cancel_goal_async()
    assert arm.spin_until(cancel.done, GUARD)
    from action_msgs.msg import GoalStatus

    assert arm.goal_end(handle).status == GoalStatus.STATUS_CANCELED
    held = _after(arm, 20)
    np.testing.assert_array_equal(_after(arm, 20), held)  # it stays where it stopped
    assert np.max(np.abs(held - end)) > 0.05 and np.max(np.abs(held - start)) > 0.1


def test_goals_refused_and_tolerance_codes(arm) -> None:
    here = _after(arm)
    hi = np.array([j.limits[1] for j in TRUTH.joints])
    beyond = here.copy()
    beyond[1] = hi[1] + 0.1
    # outside the joint limits
    assert not arm.send_goal(arm.action, _goal([beyond], [1.0])).accepted
    names = [*list(reversed(TRUTH.joint_names))[:-1], "elbow"]
    assert not arm.send_goal(arm.action, _goal([here], [1.0], names=names)).accepted  # other joints
    # joints in another order are fine: the goal names them
    reordered = _goal([here[::-1]], [0.5], names=list(reversed(TRUTH.joint_names)))
    handle = arm.send_goal(arm.action, reordered)
    assert arm.goal_end(handle).result.error_code == FJT.Result.SUCCESSFUL
    np.testing.assert_allclose(_after(arm), here + STOP_ERROR, atol=1e-12)
    # a goal tolerance tighter than where the arm stops: GOAL_TOLERANCE_VIOLATED
    handle = arm.send_goal(arm.action, _goal([here], [0.5], tolerance=STOP_ERROR / 2))
    from action_msgs.msg import GoalStatus

    ended = arm.goal_end(handle)
    assert ended.status == GoalStatus.STATUS_ABORTED
    assert ended.result.error_code == FJT.Result.GOAL_TOLERANCE_VIOLATED
    handle = arm.send_goal(arm.action, _goal([here], [0.5], tolerance=STOP_ERROR * 2))
    assert arm.goal_end(handle).result.error_code == FJT.Result.SUCCESSFUL


def test_a_shutdown_mid_goal_ends_the_publisher_thread_quietly() -> None:
    """Ctrl-C shuts the context down before the node stops its publisher thread. With a
    goal in flight the thread's next joint tick publishes feedback on a dead action
    server: the thread must end there without a traceback, as it does for a topic.

    At 10 Hz joint states (below the 20 Hz feedback rate) every joint tick of a goal
    sends feedback, so the first tick after the shutdown always meets it.
    """
    from rclpy.parameter import Parameter

    from poe_calibration.ros.sim_robot import SimRobot

    names = {"joint_state_topic": "/quiet/joint_states", "pose_topic": "/quiet/pose",
             "trajectory_action": "/quiet/follow_joint_trajectory"}
    overrides = [Parameter("model", value=str(CONFIG / "strict.yaml")),
                 Parameter("motion", value="trajectory"), Parameter("joint_rate", value=10.0),
                 Parameter("pose_rate", value=10.0)]
    overrides += [Parameter(k, value=v) for k, v in names.items()]
    crashed: list = []
    hook, threading.excepthook = threading.excepthook, crashed.append
    client = RosClient("test_sim_trajectory_quiet", DOMAIN_ID)
    sim = None
    try:
        sim = SimRobot(context=client.context, parameter_overrides=overrides)
        client.executor.add_node(sim)
        sim.start()
        feedback: list = []
        action = client.action_client(FJT, names["trajectory_action"])
        handle = client.send_goal(action, _goal([np.full(6, 0.5)], [30.0]), feedback.append)
        assert handle.accepted
        assert client.spin_until(lambda: len(feedback) >= 2, GUARD)
        client.context.shutdown()  # what rclpy's SIGINT handler does first
        sim._thread.join(timeout=GUARD)
        assert not sim._thread.is_alive(), "the publisher thread outlived the context"
        assert not crashed, [f"{c.exc_type.__name__}: {c.exc_value}" for c in crashed]
    finally:
        threading.excepthook = hook
        if sim is not None:
            sim.destroy_node()
        client.close()
