"""The calibration node follows ROS conventions: relative topic names remapped with
``-r``, the node's clock (``use_sim_time`` with a ``/clock`` publisher), and the URDF
from the latched ``robot_description`` topic.

Real nodes over Fast DDS on loopback; ``ros2 run`` for the remapping. The truths are
what the test itself publishes: the topic it publishes on, the sim time it sets on
``/clock``, the URDF text it latches.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from poe_calibration_msgs.msg import CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_domain import domain_id
from ros_rig import (
    NEEDS_ROS2,
    ROS2,
    NodeProcess,
    RosClient,
    node_rig,
    ros_environment,
    script,
    shm_clean,
    tool_pose_si,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from test_urdf_dh import PAPER_URDF

from poe_calibration.core.model.kinematics import Chain
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.ros.conversions import joint_state_msg, pose_stamped_msg, seconds_to_stamp

DOMAIN_ID = domain_id()
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "paper_6dof"
GUARD = 60.0  # s: hang guard of each wait, never expected to be reached
SIM_START = 1000.0  # s: sim time of the first /clock message, far from the wall clock
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


def test_use_sim_time_every_time_is_the_clock_topics(tmp_path: Path) -> None:
    """Zero-stamped messages take their receive time from the node's clock: under
    use_sim_time the sample's stamp and ~/status's stamp are both the /clock time."""
    truth = load_model(CONFIG / "strict.yaml")
    chain = Chain.from_model(truth)
    theta = np.full(truth.n, 0.3)
    params = [f"model:={CONFIG / 'nominal.yaml'}", "use_sim_time:=true", "window:=0.2",
              "pose_still_tol_position:=1e-5", "pose_still_tol_orientation:=1e-4",
              "status_period:=0.2"]
    with node_rig(tmp_path, DOMAIN_ID, params, "sim_time_client") as client:
        clock = client.node.create_publisher(Clock, "/clock", 10)
        pose = pose_stamped_msg(0.0, "tracker", tool_pose_si(chain, truth, theta))
        joints = joint_state_msg(0.0, truth.joint_names, theta * truth.joint_si_scale)
        assert joints.header.stamp.sec == 0 and pose.header.stamp.sec == 0
        sim = SIM_START

        def publish() -> None:  # 5 ms of sim time per round, still at theta
            nonlocal sim
            sim += 0.005
            clock.publish(Clock(clock=seconds_to_stamp(sim)))
            client.joints.publish(joints)
            client.poses.publish(pose)

        got = client.spin_until(lambda: client.statuses and client.statuses[-1].samples >= 1,
                                GUARD, each=publish)
        assert got, client.process.output()[-3000:]
        last_sim = sim
        status: CalibrationStatus = client.statuses[-1]
    samples = read_samples_csv(client.log, truth.joint_names)
    assert len(samples) >= 1
    stamp = float(samples.stamps[0])
    assert SIM_START < stamp <= last_sim, stamp  # not the wall clock (~1.8e9 s)
    status_time = status.header.stamp.sec + status.header.stamp.nanosec * 1e-9
    assert SIM_START < status_time <= last_sim + 1.0, status_time
    assert client.exit_code == 0


@NEEDS_ROS2
def test_ros2_run_remaps_the_relative_stream_topics(tmp_path: Path) -> None:
    """``ros2 run ... -r joint_states:=/other``: the node listens on /other, not on
    /joint_states; the tracker topic keeps its relative default."""
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = NodeProcess([ROS2, "run", "poe_calibration", "calibration_node", "--ros-args",
                        "-p", f"model:={CONFIG / 'nominal.yaml'}",
                        "-p", f"sample_log:={tmp_path / 'samples.csv'}",
                        "-p", "status_period:=0.2", "-r", "joint_states:=/other"],
                       env, tmp_path / "node.log")
    client = RosClient("remap_client", DOMAIN_ID)
    try:
        truth = load_model(CONFIG / "strict.yaml")
        statuses: list[CalibrationStatus] = []
        client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                        statuses.append, 10)
        other = client.node.create_publisher(JointState, "/other", 10)
        default = client.node.create_publisher(JointState, "/joint_states", 10)
        poses = client.node.create_publisher(PoseStamped, "/tracker/pose", 10)
        assert client.spin_until(lambda: other.get_subscription_count() > 0
                                 and poses.get_subscription_count() > 0, GUARD), node.output()
        msg = joint_state_msg(1.0, truth.joint_names, np.zeros(truth.n))
        assert client.spin_until(lambda: statuses and statuses[-1].joint_states > 0, GUARD,
                                 each=lambda: other.publish(msg)), node.output()
        assert default.get_subscription_count() == 0
        assert client.spin_until(lambda: _settled(statuses), GUARD)  # /other all counted
        counted = statuses[-1].joint_states
        for _ in range(20):
            default.publish(msg)
        seen = len(statuses)
        assert client.spin_until(lambda: len(statuses) >= seen + 5, GUARD)
        assert statuses[-1].joint_states == counted  # nothing taken from /joint_states
        for _ in range(5):
            other.publish(msg)
        assert client.spin_until(lambda: statuses[-1].joint_states > counted, GUARD)
    finally:
        client.close()
        code = node.stop()
        shm_clean()
    assert code == 0, node.output()[-3000:]


def test_the_model_from_the_latched_robot_description_topic(tmp_path: Path) -> None:
    """robot_description_topic: the URDF comes from a latched std_msgs/String published
    before the node starts (as robot_state_publisher does), in the node's namespace."""
    client = RosClient("description_client", DOMAIN_ID)
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = None
    try:
        latched = client.node.create_publisher(String, "/robot_a/robot_description", LATCHED)
        latched.publish(String(data=PAPER_URDF))
        base, tip = "base_link", "tool0"
        node = NodeProcess([script("calibration_node"), "--ros-args", "-r", "__ns:=/robot_a",
                            "-p", "robot_description_topic:=robot_description",
                            "-p", f"base_link:={base}", "-p", f"tip_link:={tip}",
                            "-p", f"sample_log:={tmp_path / 'samples.csv'}"],
                           env, tmp_path / "node.log")
        statuses: list[CalibrationStatus] = []
        client.node.create_subscription(CalibrationStatus, "/robot_a/poe_calibration/status",
                                        statuses.append, 10)
        assert client.spin_until(lambda: statuses, GUARD), node.output()[-3000:]
        out = node.output()
        assert "waiting for the robot description on /robot_a/robot_description" in out, out
        # the model the node built is the URDF's: the paper's 6-DoF robot
        assert "model " in out and "(6 joints" in out, out
        assert statuses[-1].expected_rank > 0
    finally:
        client.close()
        code = node.stop() if node is not None else 0
        shm_clean()
    assert code == 0


def test_no_robot_description_message_is_a_configuration_error(tmp_path: Path) -> None:
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = NodeProcess([script("calibration_node"), "--ros-args",
                        "-p", "robot_description_topic:=robot_description",
                        "-p", "robot_description_timeout:=1.0",
                        "-p", "base_link:=base", "-p", "tip_link:=tool",
                        "-p", f"sample_log:={tmp_path / 'samples.csv'}"],
                       env, tmp_path / "node.log")
    try:
        code = node.wait(GUARD)
    finally:
        node.stop()
    assert code == 2, node.output()
    assert "no message on /robot_description within 1 s" in node.output()


def _settled(statuses: list[CalibrationStatus]) -> bool:
    """The last three ~/status messages count the same joint states: none in flight."""
    return len(statuses) >= 3 and len({m.joint_states for m in statuses[-3:]}) == 1


def test_without_the_pump_the_executor_serves_streams_and_identify(tmp_path: Path) -> None:
    """On an rclpy version the pump was not checked on (``pump.POLLING`` False) the same
    entities are ordinary callbacks: the streams are counted and ``~/identify`` answers."""
    serve = ("import sys; from poe_calibration.ros import pump; pump.POLLING = False; "
             "from poe_calibration.ros.node import NODE_NAME, CalibrationNode; "
             "from poe_calibration.ros.runner import run; "
             "sys.exit(run(CalibrationNode, NODE_NAME, sys.argv))")
    env = ros_environment(DOMAIN_ID, tmp_path / "ros_log")
    node = NodeProcess([sys.executable, "-c", serve, "--ros-args",
                        "-p", f"model:={CONFIG / 'nominal.yaml'}",
                        "-p", f"sample_log:={tmp_path / 'samples.csv'}",
                        "-p", "status_period:=0.2"], env, tmp_path / "node.log", cwd=tmp_path)
    client = RosClient("no_pump_client", DOMAIN_ID)
    try:
        truth = load_model(CONFIG / "strict.yaml")
        statuses: list[CalibrationStatus] = []
        client.node.create_subscription(CalibrationStatus, "/poe_calibration/status",
                                        statuses.append, 10)
        joints = client.node.create_publisher(JointState, "/joint_states", 10)
        msg = joint_state_msg(1.0, truth.joint_names, np.zeros(truth.n))
        assert client.spin_until(lambda: statuses and statuses[-1].joint_states > 0, GUARD,
                                 each=lambda: joints.publish(msg)), node.output()
        response = client.call(Identify, "/poe_calibration/identify", Identify.Request(),
                               timeout=GUARD)
        assert response is not None, node.output()
        assert not response.success and "too few samples: have 0" in response.message
    finally:
        client.close()
        code = node.stop()
        shm_clean()
    assert code == 0, node.output()[-3000:]
