"""A live calibration of the paper's 6-DoF robot: calibration_node plus sim_robot.

    ros2 launch poe_calibration demo.launch.py

``sim_robot`` plays the true robot (the paper's "strict" 6-DoF model; tracker noise
0.02 mm / 0.2 mrad) dwelling at seeded random poses; the node starts from the nominal
model, captures a sample at every dwell and identifies in the background every
``auto_identify`` samples, publishing the model on /poe_calibration/calibrated_model
(latched) and writing RESULT.yaml to $ROS_HOME/poe_calibration/demo/. Ctrl-C ends both
cleanly (exit 0).
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NOISE_POSITION, NOISE_ORIENTATION = 2e-5, 2e-4  # m, rad: the paper's tracker


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("poe_calibration"))
    models = "package://poe_calibration/config/paper_6dof"
    node = Node(package="poe_calibration", executable="calibration_node",
                name="poe_calibration", output="screen", emulate_tty=True,
                parameters=[str(share / "config" / "calibration.params.yaml"), {
                    "model": f"{models}/nominal.yaml",
                    "session_name": LaunchConfiguration("session_name"),
                    "resume": False,  # a new demo each time (the old log is archived)
                    "window": 0.25,  # pose tolerances: from the model's noise
                    "sigma_position": NOISE_POSITION,
                    "sigma_orientation": NOISE_ORIENTATION,
                    "auto_identify": LaunchConfiguration("auto_identify"),
                }])
    sim = Node(package="poe_calibration", executable="sim_robot", name="sim_robot",
               output="screen", emulate_tty=True,
               parameters=[{"model": f"{models}/strict.yaml", "joint_rate": 200.0,
                            "pose_rate": 100.0, "dwell": 0.4, "move_time": 0.2, "seed": 7,
                            "noise_position": NOISE_POSITION,
                            "noise_orientation": NOISE_ORIENTATION}])
    return LaunchDescription([
        DeclareLaunchArgument("auto_identify", default_value="15",
                              description="identify every N new samples"),
        DeclareLaunchArgument("session_name", default_value="demo",
                              description="session folder under $ROS_HOME/poe_calibration"),
        node, sim,
    ])
