# A kinematic model identified by poe_calibration, in product-of-exponentials form:
#   T(q) = exp([S_1] theta_1) ... exp([S_n] theta_n) * M
# with theta_i = q_i * reduction_ratios[i] (see reduction_ratios below).

# stamp: time the identification finished; frame_id: the measurement frame
# (the frame the twists and the tool pose are expressed in).
std_msgs/Header header

# Joint names, in chain order (base to tool). Every array below has one entry per joint.
string[] joint_names

# Twist S_i = (v, omega) of each joint at the zero configuration, in the
# measurement frame, SI units (m, rad): linear = v (m/rad for a revolute joint,
# i.e. metres of tool-point motion per radian; unit-less direction for a
# prismatic joint), angular = omega (rad/rad: the unit rotation axis, zero for a
# prismatic joint).
geometry_msgs/Twist[] twists

# Tool frame M at the zero configuration, in the measurement frame
# (position in m, orientation as a unit quaternion).
geometry_msgs/Pose tool

# Laser-tracker targets (position-only measurement; empty without): their names and
# positions in the tool frame (m).
string[] target_names
geometry_msgs/Point[] targets

# Identified reduction ratio of each joint (dimensionless): the joint moves by
# reduction_ratios[i] * q_i (rad or m) for a reading q_i. 1.0 when not identified.
float64[] reduction_ratios

# Screw pitch of each joint (m/rad), 0 where the joint has none (pure revolute).
float64[] pitches

# Identification method used (e.g. the node's `method` parameter value).
string method

# Weighting of position against orientation residuals used by the identification.
string weighting

# Number of pose samples that went into the identification (count).
uint32 samples_used

# Numerical rank of the identification Jacobian (count) ...
uint32 rank
# ... and the rank a fully excited data set gives for this model (count).
uint32 expected_rank

# Iterations the solver took (count).
uint32 iterations

# RMS position residual over the samples used (m).
float64 rms_position

# RMS orientation residual over the samples used (rad; NaN for target points).
float64 rms_orientation
