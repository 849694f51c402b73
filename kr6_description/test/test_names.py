"""Names on the wire: relative names resolve to today's contract in the root namespace
and under a namespace otherwise; only tf and the clock stay absolute."""

from __future__ import annotations

import pytest

from kr6_description.ros import names

#: The un-namespaced contract, written out (the README's table): these must not change.
ROOT_CONTRACT = {
    names.JOINT_STATES: "/joint_states",
    names.ROBOT_DESCRIPTION: "/robot_description",
    names.GOAL_POSE: "/kr6/goal_pose",
    names.EFFORT_COMMAND: "/kr6/effort_command",
    names.PLANNED_TRAJECTORY: "/kr6/planned_trajectory",
    names.PLANNED_TOOL_PATH: "/kr6/planned_tool_path",
    names.TF: "/tf",
    names.TF_STATIC: "/tf_static",
    names.CLOCK: "/clock",
    names.COMPUTE_FK: "/kr6/compute_fk",
    names.COMPUTE_IK: "/kr6/compute_ik",
    names.COMPUTE_INVERSE_DYNAMICS: "/kr6/compute_inverse_dynamics",
    names.MOVEIT_COMPUTE_FK: "/compute_fk",
    names.MOVEIT_COMPUTE_IK: "/compute_ik",
    names.EXECUTE_MOTION: "/kr6/execute_motion",
    names.SIM_RESET: "/kr6/sim/reset",
    names.SIM_SET_STATE: "/kr6/sim/set_state",
    names.SIM_STATUS: "/kr6/sim/status",
    names.BRIDGE_STATUS: "/kr6/bridge/status",
    names.JTC_FOLLOW_JOINT_TRAJECTORY: "/joint_trajectory_controller/follow_joint_trajectory",
    names.JTC_JOINT_TRAJECTORY: "/joint_trajectory_controller/joint_trajectory",
    names.JTC_CONTROLLER_STATE: "/joint_trajectory_controller/controller_state",
    names.JTC_QUERY_STATE: "/joint_trajectory_controller/query_state",
    names.CM_LIST_CONTROLLERS: "/controller_manager/list_controllers",
    names.CM_SWITCH_CONTROLLER: "/controller_manager/switch_controller",
}
GLOBAL = {names.TF, names.TF_STATIC, names.CLOCK}


def test_root_namespace_resolves_to_the_contract():
    for name, expected in ROOT_CONTRACT.items():
        assert names.resolve(name) == expected
        assert names.resolve(name, "/") == expected


def test_a_namespace_moves_every_name_but_tf_and_clock():
    for name, root in ROOT_CONTRACT.items():
        expected = root if name in GLOBAL else f"/robot1{root}"
        assert names.resolve(name, "/robot1") == expected
        assert names.resolve(name, "/cell/robot1/") == (
            root if name in GLOBAL else f"/cell/robot1{root}")


def test_frame_prefix_follows_the_namespace():
    assert names.frame_prefix("/") == ""
    assert names.frame_prefix("") == ""
    assert names.frame_prefix("/robot1") == "robot1/"
    assert names.frame_prefix("/cell/robot1") == "cell/robot1/"


def test_contract_topics_of_several_stacks_hold_tf_once():
    topics = names.contract_topics(["/robot1", "/robot2"])
    assert topics["/robot1/joint_states"] == topics["/robot2/joint_states"] == \
        "sensor_msgs/msg/JointState"
    assert topics["/robot2/joint_trajectory_controller/joint_trajectory"] == \
        "trajectory_msgs/msg/JointTrajectory"
    assert {t for t in topics if not t.startswith(("/robot1/", "/robot2/"))} == GLOBAL
    assert len(topics) == 2 * (len(names.TOPIC_TYPES) - len(GLOBAL)) + len(GLOBAL)
    assert set(names.contract_topics()) == {names.resolve(n) for n in names.TOPIC_TYPES}


def test_split_finds_namespace_and_contract_name():
    assert names.split("/joint_states") == ("/", names.JOINT_STATES)
    assert names.split("/robot1/joint_states") == ("/robot1", names.JOINT_STATES)
    assert names.split("/cell/robot1/kr6/sim/status") == ("/cell/robot1", names.SIM_STATUS)
    assert names.split("/robot1/joint_trajectory_controller/joint_trajectory") == \
        ("/robot1", names.JTC_JOINT_TRAJECTORY)
    assert names.split("/tf") == ("/", names.TF)
    assert names.split("/robot1/tf") is None            # tf is never namespaced
    assert names.split("/robot1/my_joint_states") is None
    assert names.split("/robot1/kr6/effort_command", names.ROBOT_COMMANDS) == \
        ("/robot1", names.EFFORT_COMMAND)
    assert names.split("/robot1/joint_states", names.ROBOT_COMMANDS) is None


@pytest.mark.parametrize("text, expected", [("robot1", "/robot1"), ("/robot1", "/robot1"),
                                            ("/cell/robot_2/", "/cell/robot_2"), ("", "/"),
                                            ("/", "/")])
def test_namespace_is_fully_qualified(text, expected):
    assert names.normalize_namespace(text) == expected


@pytest.mark.parametrize("text", ["1robot", "robot-1", "cell//robot1", "robot 1", "~/x"])
def test_a_malformed_namespace_is_refused(text):
    with pytest.raises(ValueError, match="not a ROS name token"):
        names.normalize_namespace(text)
