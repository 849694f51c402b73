# One closed-form inverse-kinematics solution (joint_a1..joint_a6 order, rad).
float64[6] positions
# True if every joint lies within its position limits.
bool within_limits
# Configuration: "shoulder=front|back elbow=up|down wrist=noflip|flip".
string branch
# Weighted joint-space distance to the seed state (rad).
float64 distance_to_seed
