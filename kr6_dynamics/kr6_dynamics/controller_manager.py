"""The controller_manager of the simulated robot (pure core, no rclpy).

sim_robot hosts its controllers as gz_ros2_control hosts a ros2_control
``controller_manager`` (jazzy) inside the simulator, and answers that manager's services
(``controller_manager/list_controllers``, ``switch_controller``, ...), so that tools which
find controllers through it -- rqt_joint_trajectory_controller, MoveIt's ros2_control
manager -- find kr6's. Two controllers are built in and active from the start:

* ``joint_trajectory_controller`` (``joint_trajectory_controller/JointTrajectoryController``):
  commands ``<joint>/position`` of every joint (claimed while active), reads
  ``<joint>/position`` and ``<joint>/velocity``;
* ``joint_state_broadcaster`` (``joint_state_broadcaster/JointStateBroadcaster``):
  reads every state interface and publishes ``/joint_states``.

:meth:`ControllerManagerCore.switch` is ``switch_controller``'s rule set for these two
(``ControllerManager::switch_controller_cb``): an unknown name, activating an active or
deactivating an inactive controller fail the whole request under STRICT and are skipped
under BEST_EFFORT (the default for strictness 0, and what AUTO and FORCE_AUTO fall back
to), with upstream's messages. The hardware is one system component, ``kr6_sim``, with the
state interfaces position, velocity and effort and the command interface position of
each joint. Loading, unloading, configuring or cleaning up a controller and changing the
hardware component's state are refused (the controllers are compiled in; there is no
plugin to load): :func:`refusal` says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

JTC_NAME = "joint_trajectory_controller"
JTC_TYPE = "joint_trajectory_controller/JointTrajectoryController"
JSB_NAME = "joint_state_broadcaster"
JSB_TYPE = "joint_state_broadcaster/JointStateBroadcaster"
#: The base class every controller type derives from (``list_controller_types``).
CONTROLLER_BASE_CLASS = "controller_interface::ControllerInterface"
HARDWARE_NAME = "kr6_sim"
HARDWARE_TYPE = "system"
HARDWARE_PLUGIN = "kr6_dynamics/SimRobot"
STATE_INTERFACES = ("position", "velocity", "effort")
COMMAND_INTERFACES = ("position",)
DATA_TYPE = "double"
#: SwitchController strictness (controller_manager_msgs/srv/SwitchController).
BEST_EFFORT, STRICT, AUTO, FORCE_AUTO = 1, 2, 3, 4
ACTIVE, INACTIVE = "active", "inactive"


@dataclass
class Controller:
    """One built-in controller: interfaces ``<joint>/<interface>``; state active or
    inactive (both are configured)."""

    name: str
    type: str
    required_command_interfaces: tuple[str, ...]
    required_state_interfaces: tuple[str, ...]
    state: str = ACTIVE

    @property
    def claimed_interfaces(self) -> tuple[str, ...]:
        """The command interfaces it owns: all it requires while active, none else."""
        return self.required_command_interfaces if self.state == ACTIVE else ()


@dataclass(frozen=True)
class HardwareInterface:
    """``controller_manager_msgs/HardwareInterface``."""

    name: str
    data_type: str
    is_available: bool
    is_claimed: bool


@dataclass(frozen=True)
class SwitchResult:
    """``switch_controller``'s answer and what it changed (names, in request order)."""

    ok: bool
    message: str
    activated: tuple[str, ...] = ()
    deactivated: tuple[str, ...] = ()


class ControllerManagerCore:
    """The controllers and hardware interfaces of the simulated KR 6-2 (``joint_names``
    in the controllers' order), at ``update_rate`` Hz (the physics rate)."""

    def __init__(self, joint_names: Sequence[str], update_rate: int) -> None:
        self.joint_names = tuple(joint_names)
        self.update_rate = int(update_rate)
        self.state_interfaces = tuple(f"{j}/{i}" for j in self.joint_names
                                      for i in STATE_INTERFACES)
        self.command_interfaces = tuple(f"{j}/{i}" for j in self.joint_names
                                        for i in COMMAND_INTERFACES)
        self.controllers = {
            JTC_NAME: Controller(JTC_NAME, JTC_TYPE, self.command_interfaces,
                                 tuple(f"{j}/{i}" for j in self.joint_names
                                       for i in ("position", "velocity"))),
            JSB_NAME: Controller(JSB_NAME, JSB_TYPE, (), self.state_interfaces),
        }

    def active(self, name: str) -> bool:
        return self.controllers[name].state == ACTIVE

    def hardware_interfaces(self) -> tuple[list[HardwareInterface], list[HardwareInterface]]:
        """(command, state) interfaces of the hardware, each available; a command
        interface is claimed while an active controller owns it."""
        claimed = {i for c in self.controllers.values() for i in c.claimed_interfaces}
        return ([HardwareInterface(n, DATA_TYPE, True, n in claimed)
                 for n in self.command_interfaces],
                [HardwareInterface(n, DATA_TYPE, True, False) for n in self.state_interfaces])

    def switch(self, activate: Sequence[str], deactivate: Sequence[str],
               strictness: int) -> SwitchResult:
        """``switch_controller``: deactivate, then activate, as upstream checks them."""
        strict = strictness == STRICT
        message = ""
        requests: dict[str, list[str]] = {}
        for action, names in (("deactivate", deactivate), ("activate", activate)):
            found: list[str] = []
            failed = False
            for name in names:
                if name in self.controllers:
                    found.append(name)
                    failed = False
                    continue
                error = (f"Could not {action} controller with name '{name}' because no "
                         f"controller with this name exists")
                if strict:
                    return SwitchResult(False, error)
                message += error + "\n"
                failed = not found
            if failed:
                return SwitchResult(False, message)
            requests[action] = found
        to_deactivate, to_activate = [], []
        for name in requests["activate"]:
            if self.active(name) and name not in requests["deactivate"]:
                if strict:
                    return SwitchResult(False, f"Controller with name '{name}' is already "
                                               f"active.")
                continue
            to_activate.append(name)
        for name in requests["deactivate"]:
            if not self.active(name):
                if strict:
                    return SwitchResult(False, f"Controller with name '{name}' can not be "
                                               f"deactivated since it is not active.")
                continue
            to_deactivate.append(name)
        if not to_activate and not to_deactivate:
            return SwitchResult(True, "After checking the controllers, no controllers need to "
                                      "be activated or deactivated.")
        for name in to_deactivate:
            self.controllers[name].state = INACTIVE
        for name in to_activate:
            self.controllers[name].state = ACTIVE
        return SwitchResult(True, "", tuple(to_activate), tuple(to_deactivate))


def refusal(service: str, name: str = "") -> str:
    """Why ``service`` (load_controller, unload_controller, configure_controller,
    cleanup_controller, reload_controller_libraries, set_hardware_component_state) is
    refused here."""
    what = f" '{name}'" if name else ""
    return (f"{service}{what} refused: kr6's controllers ({JTC_NAME}, {JSB_NAME}) and its "
            f"hardware ({HARDWARE_NAME}) are built into sim_robot, loaded, configured and "
            f"active from the start; switch_controller activates and deactivates them")
