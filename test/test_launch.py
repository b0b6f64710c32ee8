"""``ros2 launch poe_calibration demo.launch.py``: a live session to an identified model,
then Ctrl-C ends the launch and both nodes with exit code 0 and no traceback.

A terminal's Ctrl-C signals the whole process group (launch and the nodes), and launch
then sends each node a SIGINT of its own while it is shutting down: the test does the
same. The wait for the model is on the latched ``~/calibrated_model`` (a late
``ros2 topic echo --once``), bounded only as a hang guard.
"""

from __future__ import annotations

from pathlib import Path

from ros_domain import domain_id
from ros_rig import (
    NEEDS_ROS2,
    ROS2,
    Ros2,
    assert_clean_launch_exit,
    ros2_launch,
    ros_environment,
)

pytestmark = NEEDS_ROS2


def test_demo_launch_identifies_and_ctrl_c_ends_it_cleanly(tmp_path: Path) -> None:
    env = ros_environment(domain_id(), tmp_path / "ros_log") | {"ROS_HOME": str(tmp_path)}
    with ros2_launch(ROS2, ("poe_calibration", "demo.launch.py", "auto_identify:=12"), env,
                     tmp_path) as launched:
        model = Ros2(env, tmp_path).echo_once("/poe_calibration/calibrated_model",
                                              guard=120)
        assert model["samples_used"] >= 12 and model["rank"] == model["expected_rank"] >= 21, model
        assert model["rms_position"] < 1e-4  # m: the paper's noise, averaged
        assert (tmp_path / "poe_calibration" / "demo" / "RESULT.yaml").is_file()
    assert_clean_launch_exit(launched, 2)


TWO_ROBOTS = '''
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch_ros.actions import PushRosNamespace

DEMO = str(Path(get_package_share_directory("poe_calibration")) / "launch" / "demo.launch.py")


def robot(name):
    return GroupAction([PushRosNamespace(name), IncludeLaunchDescription(
        PythonLaunchDescriptionSource(DEMO),
        launch_arguments={"session_name": name, "auto_identify": "12"}.items())])


def generate_launch_description():
    return LaunchDescription([robot("robot_a"), robot("robot_b")])
'''


def test_two_robots_calibrated_side_by_side_under_two_namespaces(tmp_path: Path) -> None:
    """The demo (calibration_node + sim_robot) launched twice in one graph, each under
    its own PushRosNamespace: each node calibrates from its own robot's streams only,
    and nothing is published at the root names."""
    env = ros_environment(domain_id(), tmp_path / "ros_log") | {"ROS_HOME": str(tmp_path)}
    launch_file = tmp_path / "two_robots.launch.py"
    launch_file.write_text(TWO_ROBOTS)
    ros2 = Ros2(env, tmp_path)
    with ros2_launch(ROS2, (str(launch_file),), env, tmp_path, grace=60) as launched:
        for name in ("robot_a", "robot_b"):
            model = ros2.echo_once(f"/{name}/poe_calibration/calibrated_model", guard=240)
            assert model["samples_used"] >= 12 and model["rank"] == model["expected_rank"] >= 21, (
                name, model)
            assert model["rms_position"] < 1e-4, (name, model)
            assert (tmp_path / "poe_calibration" / name / "RESULT.yaml").is_file()
        wanted = [f"/{n}/{t}" for n in ("robot_a", "robot_b")
                  for t in ("joint_states", "tracker/pose")]
        topics = ros2.until(("topic", "list", "--no-daemon", "--spin-time", "3"),
                            lambda o: all(t in o.split() for t in wanted)).split()
        for name in ("robot_a", "robot_b"):
            assert f"/{name}/joint_states" in topics and f"/{name}/tracker/pose" in topics
            # a fresh ros2 process may need more than one spin to discover both ends
            info = ros2.until(("topic", "info", "--no-daemon", "--spin-time", "3",
                               f"/{name}/joint_states"),
                              lambda o: "Publisher count: 1" in o and "Subscription count: 1" in o)
            assert "Publisher count: 1" in info and "Subscription count: 1" in info, info
        assert "/joint_states" not in topics and "/tracker/pose" not in topics, topics
    assert_clean_launch_exit(launched, 4)
