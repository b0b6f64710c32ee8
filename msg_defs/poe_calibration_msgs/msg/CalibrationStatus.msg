# Progress of a calibration session, published by the calibration node.

# stamp: time of this status; frame_id: the measurement frame.
std_msgs/Header header

# Accepted pose samples so far (count).
uint32 samples

# Current numerical rank of the identification Jacobian (count) ...
uint32 rank
# ... and the rank needed for a fully identifiable model (count).
uint32 expected_rank

# Estimated further samples needed before identification is possible (count; 0 = enough).
uint32 samples_needed

# Joint-state and tool-pose messages accepted so far (count): shows whether both streams
# arrive and whether the node keeps up with them.
uint64 joint_states
uint64 poses

# Why samples were rejected: rejected_reasons[i] (text) happened rejected_counts[i] times (count).
string[] rejected_reasons
uint32[] rejected_counts

# Names of the joints whose motion so far does not excite the model enough.
string[] poorly_excited_joints

# The next best pose to measure (D-optimal): joint values in SI (rad, m for prismatic joints),
# in the model's joint order, chosen from a fixed seeded set of candidates within the joint
# limits; empty when not computed (point mode, or next_pose_candidates = 0).
float64[] next_pose
# Its gain: log det(M + J'J) - log det M of the whitened information M (nats; 0 when empty).
float64 next_pose_gain
# Samples the suggestion was computed for (count; it lags behind samples by at most one
# next_pose_period).
uint32 next_pose_samples

# True while an identification is running.
bool identifying

# Last human-readable message of the node (text).
string last_message
