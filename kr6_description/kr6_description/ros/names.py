"""Names on the wire: the kr6 contract other ROS nodes program against.

Every name a node creates is relative (as robot_state_publisher's ``joint_states`` and
``robot_description`` and ros2_controllers' ``joint_trajectory_controller/...``), so a
stack started in a namespace (``-r __ns:=/robot1``, ``./kr6 up --namespace robot1``)
has them under it: ``/robot1/joint_states``, ``/robot1/kr6/compute_ik``. In the root
namespace they resolve to the names of the un-namespaced contract (``/joint_states``,
``/kr6/compute_ik``). Only tf and the clock stay absolute, as in ROS: ``/tf`` and
``/tf_static`` are shared by every robot, whose frames carry a prefix instead
(:func:`frame_prefix`: ``robot1/base_link``), and ``/clock`` is the one clock of a
graph.

No rclpy here: these are strings and string functions.
"""

from __future__ import annotations

import re
from typing import Iterable

JOINT_STATES = "joint_states"
ROBOT_DESCRIPTION = "robot_description"
GOAL_POSE = "kr6/goal_pose"
EFFORT_COMMAND = "kr6/effort_command"
PLANNED_TRAJECTORY = "kr6/planned_trajectory"
#: tool0 along the planned trajectory (nav_msgs/Path, base_link): what viewers draw.
PLANNED_TOOL_PATH = "kr6/planned_tool_path"
TF = "/tf"
TF_STATIC = "/tf_static"
CLOCK = "/clock"

COMPUTE_FK = "kr6/compute_fk"
COMPUTE_IK = "kr6/compute_ik"
COMPUTE_INVERSE_DYNAMICS = "kr6/compute_inverse_dynamics"
#: move_group's kinematics services (moveit_msgs types), relative like move_group's own
#: so that a namespace or a remap moves them (e.g. next to a real move_group).
MOVEIT_COMPUTE_FK = "compute_fk"
MOVEIT_COMPUTE_IK = "compute_ik"
EXECUTE_MOTION = "kr6/execute_motion"

SIM_RESET = "kr6/sim/reset"
SIM_SET_STATE = "kr6/sim/set_state"
#: Advance a lock-step sim_robot by N physics steps (kr6_interfaces/StepSimulation).
SIM_STEP = "kr6/sim/step"

#: The joint_trajectory_controller hosted by sim_robot (ros2_controllers' names).
JTC = "joint_trajectory_controller"
JTC_FOLLOW_JOINT_TRAJECTORY = f"{JTC}/follow_joint_trajectory"
JTC_JOINT_TRAJECTORY = f"{JTC}/joint_trajectory"
JTC_CONTROLLER_STATE = f"{JTC}/controller_state"
#: control_msgs/srv/QueryTrajectoryState: the running trajectory's state at a time.
JTC_QUERY_STATE = f"{JTC}/query_state"
#: The controller_manager services sim_robot answers for its built-in controllers
#: (controller_manager_msgs; ros2_control's names, relative: a namespace moves them).
CONTROLLER_MANAGER = "controller_manager"
CM_LIST_CONTROLLERS = f"{CONTROLLER_MANAGER}/list_controllers"
CM_LIST_CONTROLLER_TYPES = f"{CONTROLLER_MANAGER}/list_controller_types"
CM_LIST_HARDWARE_COMPONENTS = f"{CONTROLLER_MANAGER}/list_hardware_components"
CM_LIST_HARDWARE_INTERFACES = f"{CONTROLLER_MANAGER}/list_hardware_interfaces"
CM_SWITCH_CONTROLLER = f"{CONTROLLER_MANAGER}/switch_controller"
CM_LOAD_CONTROLLER = f"{CONTROLLER_MANAGER}/load_controller"
CM_UNLOAD_CONTROLLER = f"{CONTROLLER_MANAGER}/unload_controller"
CM_CONFIGURE_CONTROLLER = f"{CONTROLLER_MANAGER}/configure_controller"
CM_CLEANUP_CONTROLLER = f"{CONTROLLER_MANAGER}/cleanup_controller"
CM_RELOAD_CONTROLLER_LIBRARIES = f"{CONTROLLER_MANAGER}/reload_controller_libraries"
CM_SET_HARDWARE_COMPONENT_STATE = f"{CONTROLLER_MANAGER}/set_hardware_component_state"
BRIDGE_STATUS = "kr6/bridge/status"
SIM_STATUS = "kr6/sim/status"

#: Topics that command the robot (a replay into a lock-step sim_robot waits for their
#: subscriber: each message is a step), as recorded in bags (under any namespace).
ROBOT_COMMANDS = (EFFORT_COMMAND, JTC_JOINT_TRAJECTORY)

#: The frame that places every robot's base_link (robot_state_publisher's
#: ``world_frame`` in a namespaced stack).
WORLD_FRAME = "world"

#: Type of every topic of the contract, by its name as a node creates it (the recorder
#: subscribes to these from its start, :func:`contract_topics`; ``qos.TOPIC_QOS`` has
#: the profile each is published with).
TOPIC_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    GOAL_POSE: "geometry_msgs/msg/PoseStamped",
    EFFORT_COMMAND: "std_msgs/msg/Float64MultiArray",
    PLANNED_TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    PLANNED_TOOL_PATH: "nav_msgs/msg/Path",
    JTC_JOINT_TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    JTC_CONTROLLER_STATE: "control_msgs/msg/JointTrajectoryControllerState",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    CLOCK: "rosgraph_msgs/msg/Clock",
    SIM_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
    BRIDGE_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
}


_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def normalize_namespace(text: str) -> str:
    """The fully qualified namespace ``text`` names (``robot1`` and ``/robot1`` ->
    ``/robot1``; ``""`` and ``/`` -> ``/``); ValueError unless every token is a ROS name
    token (letters, digits, underscores, not starting with a digit)."""
    tokens = text.strip().strip("/").split("/") if text.strip().strip("/") else []
    bad = [t for t in tokens if not _TOKEN.fullmatch(t)]
    if bad:
        raise ValueError(f"namespace '{text}': '{bad[0]}' is not a ROS name token (letters, "
                         f"digits and underscores, not starting with a digit)")
    return "/" + "/".join(tokens)


def resolve(name: str, namespace: str = "/") -> str:
    """The fully qualified name of ``name`` in ``namespace`` (ROS's rule: an absolute
    name stays, a relative one is appended): ``resolve("joint_states", "/robot1")`` is
    ``/robot1/joint_states``, ``resolve("/tf", "/robot1")`` is ``/tf``."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def frame_prefix(namespace: str) -> str:
    """The tf frame prefix of a stack in ``namespace``: ``""`` in ``/``, ``"robot1/"`` in
    ``/robot1``, ``"cell/robot1/"`` in ``/cell/robot1``."""
    inner = namespace.strip("/")
    return f"{inner}/" if inner else ""


def contract_topics(namespaces: Iterable[str] = ("/",)) -> dict[str, str]:
    """Fully qualified topic name -> type of the contract's topics of the stacks in
    ``namespaces``; the absolute ones (``/tf``, ``/tf_static``, ``/clock``) once."""
    return {resolve(name, ns): type_name for ns in namespaces
            for name, type_name in TOPIC_TYPES.items()}


def split(topic: str, contract: Iterable[str] = TOPIC_TYPES) -> tuple[str, str] | None:
    """(namespace, contract name) of a fully qualified ``topic`` that is a name of
    ``contract`` in some namespace (``/robot1/joint_states`` -> ``("/robot1",
    "joint_states")``, ``/joint_states`` -> ``("/", "joint_states")``), else None; the
    longest contract name that matches wins."""
    best: tuple[str, str] | None = None
    for name in contract:
        if name.startswith("/"):
            if topic == name:
                return "/", name
            continue
        if topic.endswith(f"/{name}") and (best is None or len(name) > len(best[1])):
            best = (topic[:-len(name) - 1] or "/", name)
    return best
