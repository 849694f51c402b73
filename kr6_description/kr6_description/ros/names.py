"""Names on the wire: the kr6 contract other ROS nodes program against."""

JOINT_STATES = "/joint_states"
ROBOT_DESCRIPTION = "/robot_description"
GOAL_POSE = "/kr6/goal_pose"
EFFORT_COMMAND = "/kr6/effort_command"
PLANNED_TRAJECTORY = "/kr6/planned_trajectory"
#: tool0 along the planned trajectory (nav_msgs/Path, base_link): what viewers draw.
PLANNED_TOOL_PATH = "/kr6/planned_tool_path"
TF = "/tf"
TF_STATIC = "/tf_static"
CLOCK = "/clock"

COMPUTE_FK = "/kr6/compute_fk"
COMPUTE_IK = "/kr6/compute_ik"
COMPUTE_INVERSE_DYNAMICS = "/kr6/compute_inverse_dynamics"
#: move_group's kinematics services (moveit_msgs types), relative like move_group's own
#: so that a namespace or a remap moves them (e.g. next to a real move_group).
MOVEIT_COMPUTE_FK = "compute_fk"
MOVEIT_COMPUTE_IK = "compute_ik"
EXECUTE_MOTION = "/kr6/execute_motion"

SIM_RESET = "/kr6/sim/reset"
SIM_SET_STATE = "/kr6/sim/set_state"
#: Advance a lock-step sim_robot by N physics steps (kr6_interfaces/StepSimulation).
SIM_STEP = "/kr6/sim/step"

#: The joint_trajectory_controller hosted by sim_robot (ros2_controllers' names,
#: relative so that a namespaced stack keeps them under its namespace).
JTC = "joint_trajectory_controller"
JTC_FOLLOW_JOINT_TRAJECTORY = f"{JTC}/follow_joint_trajectory"
JTC_JOINT_TRAJECTORY = f"{JTC}/joint_trajectory"
JTC_CONTROLLER_STATE = f"{JTC}/controller_state"
BRIDGE_STATUS = "/kr6/bridge/status"
SIM_STATUS = "/kr6/sim/status"

#: Topics that command the robot (a replay into a lock-step sim_robot waits for their
#: subscriber: each message is a step), as recorded in bags.
ROBOT_COMMANDS = (EFFORT_COMMAND, f"/{JTC_JOINT_TRAJECTORY}")

#: Type of every topic of the contract (the recorder subscribes to these from its start;
#: ``qos.TOPIC_QOS`` has the profile each is published with).
TOPIC_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    GOAL_POSE: "geometry_msgs/msg/PoseStamped",
    EFFORT_COMMAND: "std_msgs/msg/Float64MultiArray",
    PLANNED_TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    PLANNED_TOOL_PATH: "nav_msgs/msg/Path",
    f"/{JTC_JOINT_TRAJECTORY}": "trajectory_msgs/msg/JointTrajectory",
    f"/{JTC_CONTROLLER_STATE}": "control_msgs/msg/JointTrajectoryControllerState",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    CLOCK: "rosgraph_msgs/msg/Clock",
    SIM_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
    BRIDGE_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
}
