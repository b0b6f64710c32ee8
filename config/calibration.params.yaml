# Every parameter of calibration_node (node name poe_calibration) with its default.
#
#   ros2 run poe_calibration calibration_node --ros-args \
#       --params-file $(ros2 pkg prefix poe_calibration)/share/poe_calibration/config/calibration.params.yaml \
#       -p model:=package://poe_calibration/config/paper_6dof/nominal.yaml
#
# launch/calibration.launch.py loads this file; -p and launch arguments given after it win.
# Units: SI (m, rad, s) as on every ROS interface. A name the node does not know is
# refused at start (exit 2), so a misspelt parameter never goes unnoticed.
# test_packaging.py checks that this file lists exactly the node's parameters and defaults.
/**/poe_calibration:
  ros__parameters:
    # --- Fixed for the node's life (read_only: `ros2 param set` refuses them) ---
    # Nominal MODEL.yaml (or a .urdf): an absolute path, a path relative to the working
    # directory, or package://<pkg>/<path>; required unless robot_description is given.
    model: ""
    # The robot's URDF as XML text (the usual ROS parameter) or a path / package:// URL of a
    # .urdf file; used when model is empty; needs base_link and tip_link.
    robot_description: ""
    # Take the URDF from this latched std_msgs/String topic (transient local, as
    # robot_state_publisher publishes it; relative names are in the node's namespace),
    # e.g. robot_description; waited for at start; used when model and robot_description
    # are empty. Empty: off.
    robot_description_topic: ""
    # How long to wait at start for the robot_description_topic message (s).
    robot_description_timeout: 30.0
    # URDF: the chain's base link (model from a URDF).
    base_link: ""
    # URDF: the chain's tip (tool) link (model from a URDF).
    tip_link: ""
    # sensor_msgs/JointState topic; relative, so in the node's namespace and remapped
    # with -r joint_states:=<topic>.
    joint_state_topic: joint_states
    # geometry_msgs/PoseStamped topic of the tool pose in the tracker frame (m); relative,
    # remapped with -r tracker/pose:=<topic>.
    pose_topic: tracker/pose
    # geometry_msgs/PointStamped topic of target points (m; the target named in
    # header.frame_id): point mode instead of poses. Empty: off. pose_topic must then be
    # left at its default or empty.
    point_topic: ""
    # Name of the session folder $ROS_HOME/poe_calibration/<name>/ (ROS_HOME default ~/.ros)
    # holding the default sample_log and RESULT.yaml; empty: the model's name.
    session_name: ""
    # Sample CSV log (fsync'd per sample), RESULT.yaml beside it; empty: <session
    # folder>/samples.csv. Absolute or relative to the working directory.
    sample_log: ""
    # Reload the samples already in sample_log (said at start: how many, from where); false
    # archives the old log (never deleted) and starts empty.
    resume: true
    # If set, also record the raw streams received into this new rosbag2 MCAP bag folder;
    # closed on shutdown, readable by `poe-calibrate replay`.
    record_bag: ""
    # POSES.csv of `poe-calibrate plan` (path or package:// URL): ~/status's next_pose is
    # then its row k once k samples are held, in order, instead of the next best pose;
    # empty when every row is done. Empty: the next best pose.
    planned_poses: ""
    # A folder whose POSES.csv files ~/run_plan goals may name (as well as package://
    # files and the session folder); a goal naming any other file is refused. Empty: none.
    plan_folder: ""

    # --- Can change while the node runs (`ros2 param set`; checked, refused with a reason) ---
    # Identification method: auto (free, constrained with the declared or detected
    # relations, or the prior, chosen by 5-fold held-out error) | free | constrained |
    # projection.
    method: auto
    # Residual weighting: whiten | none.
    weighting: whiten
    # Measurement noise: auto (estimated from the residuals by variance components and
    # refitted, reported in RESULT.yaml) | fixed (sigma_position / sigma_orientation, else
    # the model's).
    noise: auto
    # Frame the measurement noise lives in: measurement (a tracker, motion capture) | tool
    # (a wrist camera seeing a fixed board) | auto (the likelier); empty: the model's
    # measurement.noise_frame, else auto.
    noise_frame: ""
    # Joint compliance under gravity: auto (kept when a nested F-test and a 5-fold
    # held-out check both favour it) | off | on; empty: the model file's compliance.mode,
    # else auto.
    compliance: ""
    # Position noise for the weighting (m); 0: the model's. Range [0, 1].
    sigma_position: 0.0
    # Orientation noise for the weighting (rad); 0: the model's. Range [0, pi].
    sigma_orientation: 0.0
    # Fewest samples ~/identify accepts; 0: with method auto the fewest the frames alone
    # can be fitted and checked from (the calibration then fits what the samples
    # support), with a method named twice as many equations as parameters and 2 per
    # joint, max(ceil(2p/6), 2n); a positive value overrides that. Range [0, 10000000].
    min_samples: 0
    # Refuse, at ~/identify, samples whose units, frame, joint values (degrees for rad) or
    # quaternion order cannot be the model's (core.sanity); false lets them through.
    check_samples: true
    # Before identifying, estimate the tracker<-base and tool transforms in closed form (AX
    # = YB; full poses only): for a nominal model in the robot's base frame.
    estimate_frames: false
    # Identify in the background every N new samples once there are enough (publishes
    # ~/calibrated_model, writes RESULT.yaml); 0: only on ~/identify. Range [0, 1000000].
    auto_identify: 0
    # Capture a sample automatically at every still dwell.
    auto_capture: true
    # Stillness window (s); a sample averages it. Range [0.1, 60].
    window: 0.5
    # Largest joint spread over the window to be still (rad, or m). Range [1e-12, 1].
    joint_still_tol: 0.0001
    # Largest tool position spread over the window (m); 0: from the model's measurement
    # noise. Range [0, 1].
    pose_still_tol_position: 0.0
    # Largest tool orientation spread over the window (rad); 0: from the model's noise.
    # Range [0, pi].
    pose_still_tol_orientation: 0.0
    # How far apart joint and pose data may be in a window (s); below window. Range [0, 60].
    max_time_offset: 0.05
    # Longest hole in a stream inside the window (s). Range [0.001, 60].
    max_gap: 0.1
    # Seconds added to tracker stamps to put them on the joint clock.
    time_offset: 0.0
    # How far a message's stamp (a tracker's after time_offset) may be ahead of the node's
    # clock (s); one further ahead is dropped as future_stamp. Range [0.001, 1e+09].
    max_stamp_lead: 1.0
    # Target assumed for a point whose frame_id is not a model target name (empty: such
    # points are rejected); point mode.
    point_target: ""
    # control_msgs/action/FollowJointTrajectory server ~/run_plan sends the poses to.
    trajectory_action: /joint_trajectory_controller/follow_joint_trajectory
    # ~/run_plan: the fastest joint's peak speed of each move (rad/s, or m/s). Range
    # [1e-06, 100].
    max_joint_speed: 0.5
    # ~/run_plan: shortest move duration (s). Range [0, 3600].
    min_move_time: 0.5
    # ~/run_plan: a pose is skipped when no still capture came within this time after the
    # move (s). Range [0.1, 3600].
    capture_timeout: 10.0
    # ~/run_plan: a stream silent this long pauses the run (s). Range [0.01, 60].
    stale_timeout: 0.5
    # The tracker frame: poses in another frame_id are dropped (wrong_frame); the frame of
    # ~/markers and parent of the calibrated base on /tf_static. Empty: the frame_id of the
    # first pose accepted.
    measurement_frame: ""
    # Child frame of the calibrated measurement -> base transform on /tf_static.
    base_frame: base_link
    # Parent frame of the calibrated tool correction on /tf_static (the nominal tool frame).
    flange_frame: tool0
    # Child frame of the calibrated tool correction on /tf_static.
    tool_frame: tool0_calibrated
    # Period of ~/status (s). Range [0.01, 3600].
    status_period: 1.0
    # Candidates (random within the joint limits) for the next best pose in ~/status; 0:
    # off. Range [0, 1000000].
    next_pose_candidates: 500
    # Seed of the next-pose candidates. Range [0, 2147483647].
    next_pose_seed: 0
    # Least time between next-pose updates (s). Range [0.01, 3600].
    next_pose_period: 2.0
