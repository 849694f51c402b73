"""KR 6-2 forward/inverse kinematics core, motion planning core, kinematics_server and motion_server."""
