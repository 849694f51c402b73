"""MoveIt-typed FK/IK request handling (pure of ROS I/O): move_group's semantics, every bad
request with its MoveItErrorCodes value, results bit-identical to /kr6/compute_ik."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped
from moveit_msgs.msg import (AttachedCollisionObject, JointConstraint, MoveItErrorCodes,
                             OrientationConstraint, PositionConstraint, VisibilityConstraint)
from moveit_msgs.srv import GetPositionFK, GetPositionIK
from sensor_msgs.msg import JointState

from kr6_description.ros.conversions import pose_from_matrix
from kr6_interfaces.srv import GetPositionIK as Kr6GetPositionIK
from kr6_kinematics import moveit_kinematics as mk
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.kinematics_requests import compute_ik as kr6_compute_ik

SEED = 41
Q = [0.3, -0.4, 0.5, 0.6, -0.7, 0.8]
STAMP = Time(sec=12, nanosec=34)
JOINT_TOL = 1e-9
#: The wrist folded into the shoulder (link_1 with link_5, ...).
Q_FOLDED = [0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _joint_state(q, names=None) -> JointState:
    names = [f"joint_a{i + 1}" for i in range(6)] if names is None else names
    return JointState(name=list(names), position=[float(x) for x in q])


def _fk(kin, q, links=("tool0",), frame="base_link") -> tuple[GetPositionFK.Response, str]:
    req = GetPositionFK.Request(fk_link_names=list(links))
    req.header.frame_id = frame
    req.robot_state.joint_state = _joint_state(q)
    return mk.compute_fk(kin, req, GetPositionFK.Response(), STAMP)


def _ik_request(kin, q_target, seed=None, link="", avoid=False) -> GetPositionIK.Request:
    req = GetPositionIK.Request()
    ik = req.ik_request
    ik.group_name = "manipulator"
    ik.ik_link_name = link
    ik.avoid_collisions = avoid
    ik.pose_stamped.header.frame_id = "base_link"
    ik.pose_stamped.pose = pose_from_matrix(kin.forward_kinematics(np.array(q_target),
                                                                   link or "tool0"))
    if seed is not None:
        ik.robot_state.joint_state = _joint_state(seed)
    return req


def _ik(kin, req) -> tuple[GetPositionIK.Response, str]:
    return mk.compute_ik(kin, req, GetPositionIK.Response(), time.monotonic())


def _solution(res) -> np.ndarray:
    assert list(res.solution.joint_state.name) == [f"joint_a{i + 1}" for i in range(6)]
    return np.array(res.solution.joint_state.position)


def test_fk_poses_every_requested_frame(kin):
    links = ["tool0", "flange", "link_3", "base_link", "milling_spindle", "none", "link_6"]
    res, reason = _fk(kin, Q, links)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS and reason == ""
    assert res.error_code.source == mk.SOURCE
    assert list(res.fk_link_names) == links
    for link, pose in zip(links, res.pose_stamped):
        assert pose.header.frame_id == "base_link" and pose.header.stamp == STAMP
        expected = pose_from_matrix(kin.forward_kinematics(np.array(Q), link))
        assert pose.pose == expected


def test_fk_names_in_any_order_and_kr6_order(kin):
    order = [5, 2, 0, 4, 1, 3]
    req = GetPositionFK.Request(fk_link_names=["tool0"])
    req.robot_state.joint_state = _joint_state([Q[i] for i in order],
                                               [f"joint_a{i + 1}" for i in order])
    res, _ = mk.compute_fk(kin, req, GetPositionFK.Response(), STAMP)
    assert res.pose_stamped[0].pose == _fk(kin, Q)[0].pose_stamped[0].pose


@pytest.mark.parametrize("case, code, text", [
    ("no links", MoveItErrorCodes.INVALID_LINK_NAME, "empty"),
    ("unknown link", MoveItErrorCodes.INVALID_LINK_NAME, "gripper"),
    ("frame", MoveItErrorCodes.FRAME_TRANSFORM_FAILURE, "world"),
    ("empty state", MoveItErrorCodes.INVALID_ROBOT_STATE, "no current state"),
    ("missing joint", MoveItErrorCodes.INVALID_ROBOT_STATE, "joint_a6"),
    ("unknown joint", MoveItErrorCodes.INVALID_ROBOT_STATE, "finger"),
    ("nan", MoveItErrorCodes.INVALID_ROBOT_STATE, "NaN"),
    ("multi dof", MoveItErrorCodes.INVALID_ROBOT_STATE, "multi-DOF"),
    ("absurd", MoveItErrorCodes.INVALID_ROBOT_STATE, "absurd"),
])
def test_bad_fk_requests(kin, case, code, text):
    req = GetPositionFK.Request(fk_link_names=["tool0"])
    req.robot_state.joint_state = _joint_state(Q)
    if case == "no links":
        req.fk_link_names = []
    elif case == "unknown link":
        req.fk_link_names = ["flange", "gripper"]
    elif case == "frame":
        req.header.frame_id = "world"
    elif case == "empty state":
        req.robot_state.joint_state = JointState()
    elif case == "missing joint":
        req.robot_state.joint_state = _joint_state(Q[:5], [f"joint_a{i + 1}" for i in range(5)])
    elif case == "unknown joint":
        req.robot_state.joint_state = _joint_state(Q + [0.0], [f"joint_a{i + 1}" for i in range(6)]
                                                   + ["finger"])
    elif case == "nan":
        req.robot_state.joint_state.position[2] = math.nan
    elif case == "multi dof":
        req.robot_state.multi_dof_joint_state.joint_names = ["world_joint"]
    elif case == "absurd":
        req.robot_state.joint_state.position[0] = 1e308
    res, reason = mk.compute_fk(kin, req, GetPositionFK.Response(), STAMP)
    assert res.error_code.val == code
    assert text in reason and res.error_code.message == reason
    if case == "unknown link":  # as MoveIt: the known links are still answered
        assert list(res.fk_link_names) == ["flange"] and len(res.pose_stamped) == 1


def test_ik_is_bit_identical_to_kr6_compute_ik(kin):
    rng = np.random.default_rng(SEED)
    Q_all = rng.uniform(kin.model.q_min, kin.model.q_max, size=(300, 6))
    for q, seed in zip(Q_all, Q_all[::-1]):
        for link in ("", "flange"):
            req = _ik_request(kin, q, seed, link)
            res, reason = _ik(kin, req)
            kr6 = Kr6GetPositionIK.Request(ik_link_name=link)
            kr6.pose_stamped = req.ik_request.pose_stamped
            kr6.seed_state = _joint_state(seed)
            expected = kr6_compute_ik(kin, kr6, Kr6GetPositionIK.Response())
            assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
            assert list(res.solution.joint_state.position) == list(expected.solution.position)
            assert res.solution.joint_state.header.frame_id == "base_link"


def test_ik_round_trips_with_the_seed_as_robot_state(kin):
    rng = np.random.default_rng(SEED + 1)
    for q in rng.uniform(kin.model.q_min, kin.model.q_max, size=(200, 6)):
        res, reason = _ik(kin, _ik_request(kin, q, seed=q))
        assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
        np.testing.assert_allclose(_solution(res), q, atol=JOINT_TOL)


def test_ik_of_every_frame_fixed_to_the_flange(kin):
    for link in ("tool0", "flange", "link_6", "milling_spindle", "none"):
        res, reason = _ik(kin, _ik_request(kin, Q, seed=Q, link=link))
        assert res.error_code.val == MoveItErrorCodes.SUCCESS, (link, reason)
        np.testing.assert_allclose(_solution(res), Q, atol=JOINT_TOL)


def test_a_single_entry_of_the_pose_vector_is_the_target(kin):
    req = _ik_request(kin, Q, seed=Q, link="flange")
    ik = req.ik_request
    ik.pose_stamped_vector = [ik.pose_stamped]
    ik.ik_link_names = ["flange"]
    ik.pose_stamped = PoseStamped()   # ignored when the vector has entries (as MoveIt)
    ik.ik_link_name = "gripper"
    res, reason = _ik(kin, req)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
    np.testing.assert_allclose(_solution(res), Q, atol=JOINT_TOL)


def _bad_ik(kin, case: str) -> GetPositionIK.Request:
    req = _ik_request(kin, Q, seed=Q)
    ik = req.ik_request
    if case == "group":
        ik.group_name = "arm"
    elif case == "empty group":
        ik.group_name = ""
    elif case == "link":
        ik.ik_link_name = "link_3"
    elif case == "frame":
        ik.pose_stamped.header.frame_id = "world"
    elif case == "quaternion":
        ik.pose_stamped.pose.orientation.w += 0.1
    elif case == "nan pose":
        ik.pose_stamped.pose.position.x = math.nan
    elif case == "absurd pose":
        ik.pose_stamped.pose.position.z = 1e6
    elif case == "out of reach":
        ik.pose_stamped.pose.position.x = 5.0
    elif case == "seed joint":
        ik.robot_state.joint_state.name[0] = "joint_x"
    elif case == "seed nan":
        ik.robot_state.joint_state.position[4] = math.inf
    elif case == "multi dof":
        ik.robot_state.multi_dof_joint_state.joint_names = ["world_joint"]
    elif case == "vector sizes":
        ik.pose_stamped_vector = [ik.pose_stamped, ik.pose_stamped]
        ik.ik_link_names = ["tool0"]
    elif case == "two tips":
        ik.pose_stamped_vector = [ik.pose_stamped, ik.pose_stamped]
        ik.ik_link_names = ["tool0", "flange"]
    elif case == "position constraint":
        ik.constraints.position_constraints = [PositionConstraint()]
    elif case == "orientation constraint":
        ik.constraints.orientation_constraints = [OrientationConstraint()]
    elif case == "visibility constraint":
        ik.constraints.visibility_constraints = [VisibilityConstraint()]
    elif case == "constraint joint":
        ik.constraints.joint_constraints = [JointConstraint(joint_name="joint_a7")]
    elif case == "constraint tolerance":
        ik.constraints.joint_constraints = [JointConstraint(joint_name="joint_a1",
                                                            tolerance_above=-0.1)]
    elif case == "constraint nan":
        ik.constraints.joint_constraints = [JointConstraint(joint_name="joint_a1",
                                                            position=math.nan)]
    elif case == "constraint unsatisfiable":
        ik.constraints.joint_constraints = [JointConstraint(
            joint_name="joint_a2", position=Q[1] + 0.5, tolerance_above=0.1,
            tolerance_below=0.1)]
    elif case == "attached objects":
        ik.avoid_collisions = True
        ik.robot_state.attached_collision_objects = [AttachedCollisionObject(link_name="tool0")]
    elif case == "in collision":
        ik.pose_stamped.pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_FOLDED)))
        ik.robot_state.joint_state = _joint_state(Q_FOLDED)
        ik.avoid_collisions = True
        ik.constraints.joint_constraints = [JointConstraint(   # keep only the folded branch
            joint_name=f"joint_a{j + 1}", position=Q_FOLDED[j], tolerance_above=1e-6,
            tolerance_below=1e-6) for j in (1, 2)]
    return req


@pytest.mark.parametrize("case, code, text", [
    ("group", MoveItErrorCodes.INVALID_GROUP_NAME, "'arm'"),
    ("empty group", MoveItErrorCodes.INVALID_GROUP_NAME, "manipulator"),
    ("link", MoveItErrorCodes.INVALID_LINK_NAME, "link_3"),
    ("frame", MoveItErrorCodes.FRAME_TRANSFORM_FAILURE, "world"),
    ("quaternion", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "orientation"),
    ("nan pose", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "NaN"),
    ("absurd pose", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "absurd"),
    ("out of reach", MoveItErrorCodes.NO_IK_SOLUTION, "out of reach"),
    ("seed joint", MoveItErrorCodes.INVALID_ROBOT_STATE, "joint_x"),
    ("seed nan", MoveItErrorCodes.INVALID_ROBOT_STATE, "NaN"),
    ("multi dof", MoveItErrorCodes.INVALID_ROBOT_STATE, "multi-DOF"),
    ("vector sizes", MoveItErrorCodes.INVALID_LINK_NAME, "2 poses for 1"),
    ("two tips", MoveItErrorCodes.NO_IK_SOLUTION, "one tip"),
    ("position constraint", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "position_constraints"),
    ("orientation constraint", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
     "orientation_constraints"),
    ("visibility constraint", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
     "visibility_constraints"),
    ("constraint joint", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "joint_a7"),
    ("constraint tolerance", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "negative"),
    ("constraint nan", MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS, "finite"),
    ("constraint unsatisfiable", MoveItErrorCodes.NO_IK_SOLUTION, "violate the constraints"),
    ("attached objects", MoveItErrorCodes.COLLISION_CHECKING_UNAVAILABLE, "attached"),
    ("in collision", MoveItErrorCodes.NO_IK_SOLUTION, "self-collision"),
])
def test_bad_ik_requests(kin, case, code, text):
    res, reason = _ik(kin, _bad_ik(kin, case))
    assert res.error_code.val == code, reason
    assert text in reason and res.error_code.message == reason
    assert res.error_code.source == mk.SOURCE
    assert not res.solution.joint_state.position


def test_joint_constraints_pick_the_solution_they_allow(kin):
    """A4 constrained near Q4 - 2 pi picks that 2pi-equivalent over the seed-closest one."""
    req = _ik_request(kin, Q, seed=Q)
    target = Q[3] - 2 * math.pi
    req.ik_request.constraints.joint_constraints = [JointConstraint(
        joint_name="joint_a4", position=target, tolerance_above=0.01, tolerance_below=0.01,
        weight=1.0)]
    res, reason = _ik(kin, req)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
    q = _solution(res)
    assert abs(q[3] - target) <= 0.01
    np.testing.assert_allclose(np.delete(q, 3), np.delete(Q, 3), atol=JOINT_TOL)


def test_a_constraint_window_beyond_the_range_moves_onto_the_bound(kin):
    """MoveIt's JointConstraint::configure: a window entirely below the minimum becomes
    'at the minimum', so only a solution exactly there passes."""
    q = list(Q)
    q[4] = float(kin.model.q_min[4])
    req = _ik_request(kin, q, seed=q)
    req.ik_request.constraints.joint_constraints = [JointConstraint(
        joint_name="joint_a5", position=-10.0, tolerance_above=0.1, tolerance_below=0.1)]
    res, reason = _ik(kin, req)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
    assert abs(_solution(res)[4] - q[4]) <= 1e-9


def test_avoid_collisions_returns_a_free_solution_where_the_best_collides(kin):
    checker = kin.collision_checker
    assert checker.in_collision(np.array(Q_FOLDED))
    req = _ik_request(kin, Q_FOLDED, seed=Q_FOLDED)
    plain, _ = _ik(kin, req)
    np.testing.assert_allclose(_solution(plain), Q_FOLDED, atol=JOINT_TOL)
    req.ik_request.avoid_collisions = True
    free, reason = _ik(kin, req)
    assert free.error_code.val == MoveItErrorCodes.SUCCESS, reason
    assert not checker.in_collision(_solution(free))


def test_the_timeout_bounds_the_collision_checks(kin):
    req = _ik_request(kin, Q_FOLDED, seed=Q_FOLDED, avoid=True)
    req.ik_request.timeout = Duration(sec=0, nanosec=1)
    res = mk.compute_ik(kin, req, GetPositionIK.Response(), time.monotonic() - 1.0)[0]
    assert res.error_code.val == MoveItErrorCodes.NO_IK_SOLUTION
    assert "timeout" in res.error_code.message
    req.ik_request.timeout = Duration(sec=5)
    assert _ik(kin, req)[0].error_code.val == MoveItErrorCodes.SUCCESS
    req.ik_request.timeout = Duration(sec=0)   # no timeout
    assert mk.compute_ik(kin, req, GetPositionIK.Response(),
                         time.monotonic() - 100.0)[0].error_code.val == MoveItErrorCodes.SUCCESS


def test_a_frame_prefix_names_the_base_of_fk_and_ik(kin):
    """In /robot1 (prefix robot1/): FK answers in robot1/base_link, IK takes a pose there
    and its solution names it; base_link alone is refused (another robot's base)."""
    req = GetPositionFK.Request(fk_link_names=["tool0"])
    req.header.frame_id = "robot1/base_link"
    req.robot_state.joint_state = _joint_state(Q)
    res, reason = mk.compute_fk(kin, req, GetPositionFK.Response(), STAMP, "robot1/")
    assert reason == "" and res.pose_stamped[0].header.frame_id == "robot1/base_link"
    req.header.frame_id = "base_link"
    res, reason = mk.compute_fk(kin, req, GetPositionFK.Response(), STAMP, "robot1/")
    assert res.error_code.val == MoveItErrorCodes.FRAME_TRANSFORM_FAILURE, reason
    ik = _ik_request(kin, Q, Q)
    ik.ik_request.pose_stamped.header.frame_id = "robot1/base_link"
    res, reason = mk.compute_ik(kin, ik, GetPositionIK.Response(), time.monotonic(),
                                "robot1/")
    assert res.error_code.val == MoveItErrorCodes.SUCCESS, reason
    assert res.solution.joint_state.header.frame_id == "robot1/base_link"
    res, reason = _ik(kin, ik)
    assert res.error_code.val == MoveItErrorCodes.FRAME_TRANSFORM_FAILURE, reason
