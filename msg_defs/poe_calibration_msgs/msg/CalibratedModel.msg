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

# Joint compliance under gravity (all empty for a geometric model). A reading q
# deflects joint i to theta_i = q_i + sum over the terms k of joint i of
# compliance_coefficients[k] * tau_k(q), where tau_k is the gravity torque about joint
# i's axis of the term's point masses, evaluated in the chain of
# compliance_reference_twists at the readings q: a mass m at zero-configuration
# position c0, moved by joints up to compliance_mass_links, gives
# m * ((g x omega_i) . (c(q) - a_i(q))) with g the unit gravity direction, omega_i and
# a_i joint i's axis direction and a point on it (lever arms in m; m in kg times
# 9.80665 m/s^2 for source "masses", 1 for unit masses of source "geometry").
# Source of the point masses: "geometry" (unit masses placed from the geometry) or
# "masses" (the links' own, kg); empty: no compliance term.
string compliance_source
# Unit gravity direction in the measurement frame.
geometry_msgs/Vector3 compliance_gravity
# The point masses: name, index of the last joint that moves it (0-based), position at
# the zero configuration in the measurement frame (m) and mass (kg; 1 for geometry).
string[] compliance_mass_names
uint32[] compliance_mass_links
geometry_msgs/Point[] compliance_mass_positions
float64[] compliance_masses
# The terms: the joint deflected (0-based index) and the masses loading it
# (names joined by "+").
uint32[] compliance_term_joints
string[] compliance_term_masses
# Each term's coefficient (rad/m for geometry; rad/(N m) for masses, the inverse of
# the joint's stiffness) and its standard deviation (NaN when not estimated).
float64[] compliance_coefficients
float64[] compliance_sigmas
# The nominal twists the torques are evaluated with (SI, as twists above).
geometry_msgs/Twist[] compliance_reference_twists
# What the identification decided about the term, and why (auto: the F-test and the
# held-out errors).
string compliance_decision
