"""A driven calibration session of the paper's 6-DoF robot: calibration_node plus
sim_robot serving FollowJointTrajectory, ready for ``~/run_plan``.

    ros2 launch poe_calibration session.launch.py
    ros2 action send_goal --feedback /poe_calibration/run_plan \\
        poe_calibration_msgs/action/RunPlan \\
        "{poses_file: '', verification_count: 10, identify: true}"

``sim_robot`` plays the true robot (the paper's "strict" 6-DoF model; tracker noise
0.02 mm / 0.2 mrad) holding still until driven, at
/joint_trajectory_controller/follow_joint_trajectory as a ros2_control arm would serve
it; the node starts from the nominal model with ``planned_poses`` the 50 poses of
config/paper_6dof/poses_50.csv (``poe-calibrate plan --count 50 --seed 1``), so an empty
``poses_file`` drives those. Samples and RESULT.yaml go to
$ROS_HOME/poe_calibration/<session_name>/. Ctrl-C ends both cleanly (exit 0).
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
                    "planned_poses": LaunchConfiguration("planned_poses"),
                    "session_name": LaunchConfiguration("session_name"),
                    "resume": False,  # a new session each launch (the old log is archived)
                    "window": 0.25,  # pose tolerances: from the model's noise
                    "sigma_position": NOISE_POSITION,
                    "sigma_orientation": NOISE_ORIENTATION,
                    "max_joint_speed": LaunchConfiguration("max_joint_speed"),
                    "min_move_time": 0.3,
                }])
    sim = Node(package="poe_calibration", executable="sim_robot", name="sim_robot",
               output="screen", emulate_tty=True,
               parameters=[{"model": f"{models}/strict.yaml", "motion": "trajectory",
                            "joint_rate": 200.0, "pose_rate": 100.0,
                            "noise_position": NOISE_POSITION,
                            "noise_orientation": NOISE_ORIENTATION}])
    return LaunchDescription([
        DeclareLaunchArgument("planned_poses", default_value=f"{models}/poses_50.csv",
                              description="POSES.csv ~/run_plan drives when its goal names "
                                          "none"),
        DeclareLaunchArgument("max_joint_speed", default_value="3.0",
                              description="fastest joint's peak speed of a move (rad/s)"),
        DeclareLaunchArgument("session_name", default_value="session",
                              description="session folder under $ROS_HOME/poe_calibration"),
        node, sim,
    ])
