"""System tests: the controller_manager services sim_robot answers, used as ros2_control's
clients use them -- rqt_joint_trajectory_controller's discovery, switch_controller.

Only standard types on the wire (controller_manager_msgs, control_msgs, trajectory_msgs).
"""

from __future__ import annotations

import math
import xml.dom.minidom

import numpy as np
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTrajectoryControllerState
from control_msgs.srv import QueryTrajectoryState
from controller_manager_msgs.srv import (CleanupController, ConfigureController,
                                         ListControllers, ListControllerTypes,
                                         ListHardwareComponents, ListHardwareInterfaces,
                                         LoadController, ReloadControllerLibraries,
                                         SetHardwareComponentState, SwitchController,
                                         UnloadController)
from lifecycle_msgs.msg import State
from trajectory_msgs.msg import JointTrajectory

from kr6_bringup_scripts.cli import EXIT_ERROR, EXIT_OK
from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.urdf import robot_urdf
from test_joint_trajectory_controller import (AT_REST_RAD_S, GOAL_SLACK_S, HOME, JOINTS,
                                              REACHED_TOL_RAD, START_TIMEOUT_S, _point,
                                              _trajectory)
from test_joint_trajectory_controller import jtc as robot  # noqa: F401 -- the fixture

#: rqt_joint_trajectory_controller's ``cm_services`` (utils.py, ros2_controllers jazzy):
#: a namespace is a controller manager only if it has every one, with these types.
RQT_CM_SERVICES = {
    "list_controllers": "controller_manager_msgs/srv/ListControllers",
    "list_controller_types": "controller_manager_msgs/srv/ListControllerTypes",
    "load_controller": "controller_manager_msgs/srv/LoadController",
    "unload_controller": "controller_manager_msgs/srv/UnloadController",
    "switch_controller": "controller_manager_msgs/srv/SwitchController",
    "reload_controller_libraries": "controller_manager_msgs/srv/ReloadControllerLibraries",
}
CALL_TIMEOUT_S = 10.0
MODEL = default_model()


def _call(ros, srv_type, name: str, request=None, attempts: int = 3):
    client = ros.node.create_client(srv_type, name, qos_profile=qos.SERVICES)
    return ros.call(client, request or srv_type.Request(), CALL_TIMEOUT_S, attempts)


def _switch(ros, activate=(), deactivate=(), strictness=SwitchController.Request.STRICT):
    """One switch_controller call, sent once (a switch is not idempotent)."""
    request = SwitchController.Request(activate_controllers=list(activate),
                                       deactivate_controllers=list(deactivate),
                                       strictness=strictness)
    return _call(ros, SwitchController, names.CM_SWITCH_CONTROLLER, request, attempts=1)


def _controllers(ros) -> dict:
    return {c.name: c for c in _call(ros, ListControllers, names.CM_LIST_CONTROLLERS).controller}


def test_rqt_joint_trajectory_controller_finds_and_drives_the_controller(robot):
    """What rqt_joint_trajectory_controller does (ros2_controllers jazzy, without Qt):
    controller managers are the namespaces with a ``list_controllers`` service and all
    of ``cm_services`` with their types; an active controller whose type contains
    JointTrajectoryController is offered, its joints read from its required position
    state interfaces; its topics live one level above the manager."""
    ros = robot.ros
    managers = []

    def found() -> bool:
        services = dict((n, t[0]) for n, t in ros.node.get_service_names_and_types())
        managers[:] = [n.split("/list_controllers")[0] or "/" for n in services
                       if "/list_controllers" in n]
        return bool(managers) and all(
            services.get(managers[0].rstrip("/") + "/" + srv) == srv_type
            for srv, srv_type in RQT_CM_SERVICES.items())
    assert ros.spin_until(found, START_TIMEOUT_S), managers
    assert managers == ["/controller_manager"]
    listed = _call(ros, ListControllers, managers[0] + "/list_controllers").controller
    running = [c for c in listed if "JointTrajectoryController" in c.type and
               "active" in c.state]
    assert [c.name for c in running] == ["joint_trajectory_controller"]
    joints = []
    for interface in running[0].required_state_interfaces:
        name, kind = interface.rsplit("/", 1)
        if kind == "position" and name not in joints:
            joints.append(name)
    assert joints == JOINTS
    # It offers the controller only if /robot_description gives every joint a position and
    # velocity limit (joint_limits_urdf.py): robot_state_publisher's default description.
    urdf = xml.dom.minidom.parseString(robot_urdf(MODEL, MODEL.default_tool))
    limits = {j.getAttribute("name"): j.getElementsByTagName("limit")
              for j in urdf.getElementsByTagName("joint")}
    for joint in joints:
        (limit,) = limits[joint]
        values = [limit.getAttribute(a) for a in ("lower", "upper", "velocity")]
        assert all(v and math.isfinite(float(v)) for v in values), (joint, values)
    controller_ns = managers[0].rsplit("/", 1)[0] + "/" + running[0].name
    states = []
    ros.node.create_subscription(JointTrajectoryControllerState,
                                 controller_ns + "/controller_state", states.append, 1)
    command = ros.node.create_publisher(JointTrajectory, controller_ns + "/joint_trajectory", 1)
    assert ros.spin_until(lambda: command.get_subscription_count() > 0 and states,
                          START_TIMEOUT_S)
    target = HOME + np.array([0.1, -0.1, 0.1, 0.2, -0.1, 0.2])
    command.publish(_trajectory([_point(target, 1.0)], joints))
    assert ros.spin_until(lambda: np.abs(robot.q - target).max() < REACHED_TOL_RAD and
                          np.abs(robot.v).max() < AT_REST_RAD_S, 1.0 + GOAL_SLACK_S), robot.q


def test_switch_controller_deactivates_and_activates_the_trajectory_controller(robot):
    ros = robot.ros
    assert _call(ros, SwitchController, names.CM_SWITCH_CONTROLLER, SwitchController.Request(
        activate_controllers=["joint_trajectory_controller"],
        strictness=SwitchController.Request.BEST_EFFORT)).ok, "idempotent: nothing to do"
    far = HOME + np.array([0.6, -0.4, 0.5, 0.8, -0.5, 0.9])
    handle = robot.send(FollowJointTrajectory.Goal(trajectory=_trajectory([_point(far, 6.0)])))
    assert ros.spin_until(lambda: np.abs(robot.v).max() > 0.01, GOAL_SLACK_S), "moving"
    answer = _switch(ros, deactivate=["joint_trajectory_controller"])
    assert answer.ok and answer.message == ""
    result = robot.result(handle, 6.0)
    assert result.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert result.error_string == "Current goal cancelled during deactivate transition."
    robot.settle()
    assert np.abs(robot.q - far).max() > 0.1, "stopped on the way"
    jtc = _controllers(ros)["joint_trajectory_controller"]
    assert jtc.state == "inactive" and list(jtc.claimed_interfaces) == []
    command = _call(ros, ListHardwareInterfaces, names.CM_LIST_HARDWARE_INTERFACES)
    assert not any(i.is_claimed for i in command.command_interfaces)
    rejected = robot.action.send_goal_async(FollowJointTrajectory.Goal(
        trajectory=_trajectory([_point(HOME, 1.0)])))
    assert ros.spin_until(rejected.done, GOAL_SLACK_S)
    assert not rejected.result().accepted, "no goal while inactive"
    query = _call(ros, QueryTrajectoryState, names.JTC_QUERY_STATE)
    assert not query.success and "not active" in query.message
    again = _switch(ros, deactivate=["joint_trajectory_controller"])
    assert not again.ok and "can not be deactivated since it is not active" in again.message
    assert _switch(ros, activate=["joint_trajectory_controller"]).ok
    assert _controllers(ros)["joint_trajectory_controller"].state == "active"
    result = robot.run(_trajectory([_point(HOME, 2.0)]))
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string


def test_deactivating_the_joint_state_broadcaster_stops_joint_states(robot):
    ros = robot.ros
    assert _call(ros, ListControllers, names.CM_LIST_CONTROLLERS).controller
    assert _switch(ros, deactivate=["joint_state_broadcaster"]).ok
    # Messages sent before the switch may still be on their way: let them come in.
    ros.spin_for(0.5)
    stopped = len(robot.states)
    ros.spin_for(1.0)
    assert len(robot.states) == stopped, "no /joint_states while the broadcaster is inactive"
    assert _switch(ros, activate=["joint_state_broadcaster"]).ok
    assert ros.spin_until(lambda: len(robot.states) > stopped + 10, START_TIMEOUT_S)


def test_the_other_manager_services_answer_and_refuse_what_kr6_cannot_do(robot):
    ros = robot.ros
    types = _call(ros, ListControllerTypes, names.CM_LIST_CONTROLLER_TYPES)
    assert sorted(types.types) == ["joint_state_broadcaster/JointStateBroadcaster",
                                   "joint_trajectory_controller/JointTrajectoryController"]
    assert set(types.base_classes) == {"controller_interface::ControllerInterface"}
    (component,) = _call(ros, ListHardwareComponents,
                         names.CM_LIST_HARDWARE_COMPONENTS).component
    assert component.name == "kr6_sim" and component.type == "system"
    assert component.state.id == State.PRIMARY_STATE_ACTIVE and component.state.label == "active"
    assert [i.name for i in component.command_interfaces] == [f"{j}/position" for j in JOINTS]
    assert all(i.is_claimed for i in component.command_interfaces)
    assert [i.name for i in component.state_interfaces] == [
        f"{j}/{k}" for j in JOINTS for k in ("position", "velocity", "effort")]
    controllers = _controllers(ros)
    assert controllers["joint_state_broadcaster"].state == "active"
    assert controllers["joint_trajectory_controller"].update_rate == 1000
    for srv_type, name, request in (
            (LoadController, names.CM_LOAD_CONTROLLER, LoadController.Request(name="x")),
            (UnloadController, names.CM_UNLOAD_CONTROLLER,
             UnloadController.Request(name="joint_trajectory_controller")),
            (ConfigureController, names.CM_CONFIGURE_CONTROLLER,
             ConfigureController.Request(name="joint_trajectory_controller")),
            (CleanupController, names.CM_CLEANUP_CONTROLLER,
             CleanupController.Request(name="joint_trajectory_controller")),
            (ReloadControllerLibraries, names.CM_RELOAD_CONTROLLER_LIBRARIES, None)):
        assert not _call(ros, srv_type, name, request).ok, name
    hardware = _call(ros, SetHardwareComponentState, names.CM_SET_HARDWARE_COMPONENT_STATE,
                     SetHardwareComponentState.Request(name="kr6_sim", target_state=State(
                         id=State.PRIMARY_STATE_INACTIVE, label="inactive")))
    assert not hardware.ok and hardware.state.id == State.PRIMARY_STATE_ACTIVE
    assert _controllers(ros)["joint_trajectory_controller"].state == "active", "unchanged"


def test_a_motion_the_inactive_controller_never_ran_fails(ros):
    """motion_server streams to the trajectory controller; with it deactivated nothing
    moves, and the goal fails saying so (the deviation from the path alone would not
    tell: the robot stands on the path's first point)."""
    sim = ros.start("sim_robot")
    motion = ros.start("motion_server")
    assert ros.spin_until(lambda: ros.node.count_publishers(names.JOINT_STATES) > 0 and
                          ros.node.count_subscribers(names.JTC_JOINT_TRAJECTORY) > 0 and
                          ros.node.count_publishers(names.JTC_JOINT_TRAJECTORY) > 0,
                          START_TIMEOUT_S), sim.tail() + motion.tail()
    assert _switch(ros, deactivate=["joint_trajectory_controller"]).ok
    target = [str(x) for x in HOME + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])]
    result, _ = ros.run_cli("move", "ptp", *target, "--timeout", "20")
    assert result.returncode == EXIT_ERROR, result.stdout
    assert "did not reach the end of the motion: joint_a1 is 0.3" in result.stderr, result
    assert _switch(ros, activate=["joint_trajectory_controller"]).ok
    result, _ = ros.run_cli("move", "ptp", *target, "--timeout", "20")
    assert result.returncode == EXIT_OK, result.stderr
