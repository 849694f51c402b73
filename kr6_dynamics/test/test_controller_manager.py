"""sim_robot's controller_manager core: the two built-in controllers and switch_controller's
rules (ros2_control jazzy ``ControllerManager::switch_controller_cb``)."""

from __future__ import annotations

import pytest

from kr6_description.model import load_model
from kr6_dynamics import controller_manager as cm

JOINTS = list(load_model().joint_names)
UNKNOWN_MESSAGE = ("Could not {} controller with name 'gripper_controller' because no "
                   "controller with this name exists")


def _core() -> cm.ControllerManagerCore:
    return cm.ControllerManagerCore(JOINTS, 1000)


def test_both_controllers_start_active_with_ros2_control_interface_names():
    core = _core()
    jtc, jsb = core.controllers[cm.JTC_NAME], core.controllers[cm.JSB_NAME]
    assert (jtc.type, jsb.type) == (cm.JTC_TYPE, cm.JSB_TYPE)
    assert jtc.state == jsb.state == cm.ACTIVE
    assert jtc.claimed_interfaces == tuple(f"{j}/position" for j in JOINTS)
    assert jtc.required_state_interfaces == tuple(
        f"{j}/{i}" for j in JOINTS for i in ("position", "velocity"))
    assert jsb.claimed_interfaces == () and len(jsb.required_state_interfaces) == 18
    command, state = core.hardware_interfaces()
    assert [i.name for i in command] == list(jtc.claimed_interfaces)
    assert all(i.is_claimed and i.is_available for i in command)
    assert [i.name for i in state] == list(jsb.required_state_interfaces)
    assert not any(i.is_claimed for i in state)


@pytest.mark.parametrize("strictness", [0, cm.BEST_EFFORT, cm.STRICT, cm.AUTO, cm.FORCE_AUTO])
def test_deactivate_then_activate_releases_and_claims_the_interfaces(strictness):
    core = _core()
    result = core.switch([], [cm.JTC_NAME], strictness)
    assert result == cm.SwitchResult(True, "", (), (cm.JTC_NAME,))
    assert not core.active(cm.JTC_NAME) and core.controllers[cm.JTC_NAME].claimed_interfaces == ()
    assert not any(i.is_claimed for i in core.hardware_interfaces()[0])
    assert core.switch([cm.JTC_NAME], [], strictness) == cm.SwitchResult(
        True, "", (cm.JTC_NAME,), ())
    assert all(i.is_claimed for i in core.hardware_interfaces()[0])


def test_strict_refuses_the_whole_request_best_effort_skips_what_cannot_be_done():
    core = _core()
    strict = core.switch(["gripper_controller"], [cm.JSB_NAME], cm.STRICT)
    assert strict == cm.SwitchResult(False, UNKNOWN_MESSAGE.format("activate"))
    assert core.active(cm.JSB_NAME), "nothing switched"
    assert core.switch([cm.JTC_NAME], [], cm.STRICT) == cm.SwitchResult(
        False, f"Controller with name '{cm.JTC_NAME}' is already active.")
    best = core.switch(["gripper_controller", cm.JTC_NAME], [cm.JSB_NAME], cm.BEST_EFFORT)
    assert best == cm.SwitchResult(True, "", (), (cm.JSB_NAME,)), "the possible part done"
    assert core.switch([], [cm.JSB_NAME], cm.STRICT) == cm.SwitchResult(
        False, f"Controller with name '{cm.JSB_NAME}' can not be deactivated since it is "
               f"not active.")


def test_only_unknown_names_fail_and_nothing_to_do_succeeds():
    core = _core()
    only_unknown = core.switch([], ["gripper_controller"], cm.BEST_EFFORT)
    assert not only_unknown.ok
    assert only_unknown.message == UNKNOWN_MESSAGE.format("deactivate") + "\n"
    assert core.switch([cm.JTC_NAME, cm.JSB_NAME], [], cm.BEST_EFFORT) == cm.SwitchResult(
        True, "After checking the controllers, no controllers need to be activated or "
              "deactivated.")
    assert core.switch([], [], cm.STRICT).ok


def test_activating_and_deactivating_the_same_active_controller_restarts_it():
    core = _core()
    result = core.switch([cm.JTC_NAME], [cm.JTC_NAME], cm.STRICT)
    assert result == cm.SwitchResult(True, "", (cm.JTC_NAME,), (cm.JTC_NAME,))
    assert core.active(cm.JTC_NAME)


def test_refusals_say_what_and_why():
    text = cm.refusal("load_controller", "gripper_controller")
    assert text.startswith("load_controller 'gripper_controller' refused: ")
    assert cm.JTC_NAME in text and "switch_controller" in text
