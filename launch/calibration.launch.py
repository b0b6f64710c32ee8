"""calibration_node with config/calibration.params.yaml, plus launch arguments.

    ros2 launch poe_calibration calibration.launch.py \
        model:=package://poe_calibration/config/paper_6dof/nominal.yaml method:=constrained

An argument left empty keeps the params file's value; ``params_file`` names another
file (every parameter and its default: config/calibration.params.yaml). Ctrl-C ends the
node cleanly (exit 0).
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.launch_context import LaunchContext
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from poe_calibration.ros.parameters import METHODS

ARGUMENTS = {
    "model": "nominal MODEL.yaml or .urdf (path, or package://<pkg>/<path>)",
    "method": "identification method: " + " | ".join(METHODS),
    "joint_state_topic": "sensor_msgs/JointState topic",
    "pose_topic": "geometry_msgs/PoseStamped topic of the tool pose (m)",
    "point_topic": "geometry_msgs/PointStamped topic of target points: point mode",
    "sample_log": "sample CSV log (default: $ROS_HOME/poe_calibration/<session>/samples.csv)",
    "session_name": "session folder name under $ROS_HOME/poe_calibration (default: the model's)",
}


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("poe_calibration"))
    return LaunchDescription([
        DeclareLaunchArgument("params_file",
                              default_value=str(share / "config" / "calibration.params.yaml"),
                              description="parameters file of the node"),
        *(DeclareLaunchArgument(name, default_value="", description=f"{text}; empty: the "
                                "params file's value") for name, text in ARGUMENTS.items()),
        OpaqueFunction(function=_node),
    ])


def _node(context: LaunchContext) -> list[Node]:
    given = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    return [Node(package="poe_calibration", executable="calibration_node",
                 name="poe_calibration", output="screen", emulate_tty=True,
                 parameters=[LaunchConfiguration("params_file").perform(context),
                             {name: value for name, value in given.items() if value}])]
