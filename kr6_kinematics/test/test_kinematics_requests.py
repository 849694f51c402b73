"""The kinematics services' request handling (pure of ROS I/O): error codes for
malformed, absurd and limit-violating requests, and finite results."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose
from sensor_msgs.msg import JointState

from kr6_description.ros.conversions import pose_from_matrix
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from kr6_kinematics.kinematics_requests import (POSITION_MAX, RequestError, compute_fk,
                                              compute_ik)

#: Issue 15: the flange pose of this q is reachable only with A2 = 90 deg (limit 35 deg).
Q_A2_BEYOND_LIMIT = [0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0]
#: Issue 11: finite but absurd values of the outside fuzz run.
ABSURD = 1e308
Q_HOME = [0.0, -math.pi / 2, math.pi / 2, 0.0, math.pi / 4, 0.0]


def _fk(kin, q, links=("flange",)) -> GetPositionFK.Response:
    req = GetPositionFK.Request(fk_link_names=list(links),
                                robot_state=JointState(position=list(q)))
    return compute_fk(kin, req, GetPositionFK.Response())


def _ik_request(pose: Pose, link: str = "flange", seed=None,
                include_out_of_limits: bool = False) -> GetPositionIK.Request:
    req = GetPositionIK.Request(ik_link_name=link, include_out_of_limits=include_out_of_limits)
    req.pose_stamped.header.frame_id = "base_link"
    req.pose_stamped.pose = pose
    if seed is not None:
        req.seed_state = JointState(position=list(seed))
    return req


def _refused(handler, kin, req, res) -> RequestError:
    with pytest.raises(RequestError) as info:
        handler(kin, req, res)
    return info.value


def test_a_pose_reachable_only_outside_the_limits_is_joint_limits_violated(kin):
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_A2_BEYOND_LIMIT), "flange"))
    error = _refused(compute_ik, kin, _ik_request(pose), GetPositionIK.Response())
    assert error.code == ErrorCodes.JOINT_LIMITS_VIOLATED, str(error)
    assert "joint_a2" in str(error)
    res = GetPositionIK.Response()
    error = _refused(compute_ik, kin, _ik_request(pose, include_out_of_limits=True), res)
    assert error.code == ErrorCodes.JOINT_LIMITS_VIOLATED
    assert res.solutions and not any(s.within_limits for s in res.solutions)
    assert any(np.allclose(s.positions, Q_A2_BEYOND_LIMIT, atol=1e-9) for s in res.solutions)


def test_a_pose_out_of_reach_is_no_ik_solution(kin):
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "flange"))
    pose.position.x = 3.0
    error = _refused(compute_ik, kin, _ik_request(pose), GetPositionIK.Response())
    assert error.code == ErrorCodes.NO_IK_SOLUTION and "out of reach" in str(error)


@pytest.mark.parametrize("joint", range(6))
def test_fk_refuses_absurd_positions_and_answers_out_of_limit_ones(kin, joint):
    q = list(Q_HOME)
    q[joint] = ABSURD
    error = _refused(compute_fk, kin, GetPositionFK.Request(
        robot_state=JointState(position=q)), GetPositionFK.Response())
    assert error.code == ErrorCodes.INVALID_ROBOT_STATE
    assert f"joint_a{joint + 1}" in str(error) and "absurd" in str(error)
    q[joint] = kin.model.q_max[joint] + 1.0       # outside the limits, not absurd
    res = _fk(kin, q)
    p = res.pose_stamped[0].pose.position
    assert all(math.isfinite(v) for v in (p.x, p.y, p.z))


def test_ik_refuses_an_absurd_seed_and_target(kin):
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "flange"))
    error = _refused(compute_ik, kin, _ik_request(pose, seed=[ABSURD] * 6),
                     GetPositionIK.Response())
    assert error.code == ErrorCodes.INVALID_ROBOT_STATE and "seed_state" in str(error)
    for axis in ("x", "y", "z"):
        far = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "flange"))
        setattr(far.position, axis, ABSURD)
        error = _refused(compute_ik, kin, _ik_request(far), GetPositionIK.Response())
        assert error.code == ErrorCodes.INVALID_GOAL and f"{axis} = 1e+308" in str(error)
        setattr(far.position, axis, POSITION_MAX * 0.999)     # far but sane: out of reach
        error = _refused(compute_ik, kin, _ik_request(far), GetPositionIK.Response())
        assert error.code == ErrorCodes.NO_IK_SOLUTION


def test_every_answer_is_finite_for_seeds_at_the_absurd_bound(kin, random_q):
    """Seeds just inside the refusal bound still give finite distances and solutions."""
    model = kin.model
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "tool0"))
    for seed in (model.q_max + 2 * math.pi - 1e-9, model.q_min - 2 * math.pi + 1e-9,
                 *random_q(20, seed=11)):
        res = compute_ik(kin, _ik_request(pose, "tool0", seed, True), GetPositionIK.Response())
        assert np.isfinite(res.solution.position).all()
        assert all(math.isfinite(s.distance_to_seed) and np.isfinite(s.positions).all()
                   for s in res.solutions)


def test_avoid_collisions_lists_only_collision_free_solutions(kin):
    """Q_HOME (this file's seed pose) has the wrist folded into the shoulder: its own
    branch is dropped with avoid_collisions, the best answer becomes another one."""
    checker = kin.collision_checker
    assert checker.in_collision(np.array(Q_HOME))
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "flange"))
    plain = compute_ik(kin, _ik_request(pose, seed=Q_HOME), GetPositionIK.Response())
    np.testing.assert_allclose(plain.solution.position, Q_HOME, atol=1e-9)
    req = _ik_request(pose, seed=Q_HOME)
    req.avoid_collisions = True
    free = compute_ik(kin, req, GetPositionIK.Response())
    assert not checker.in_collision(np.array(free.solution.position))
    assert free.solutions and len(free.solutions) < len(plain.solutions)
    assert not any(checker.in_collision(np.array(s.positions)) for s in free.solutions)


def test_a_pose_reachable_only_in_collision_is_no_ik_solution(kin, random_q):
    checker = kin.collision_checker
    for q in random_q(20_000, seed=13):
        pose = pose_from_matrix(kin.forward_kinematics(q, "flange"))
        plain = compute_ik(kin, _ik_request(pose, seed=q), GetPositionIK.Response())
        if all(checker.in_collision(np.array(s.positions)) for s in plain.solutions):
            req = _ik_request(pose, seed=q)
            req.avoid_collisions = True
            res = GetPositionIK.Response()
            error = _refused(compute_ik, kin, req, res)
            assert error.code == ErrorCodes.NO_IK_SOLUTION and "self-collision" in str(error)
            assert not res.solutions
            return
    pytest.fail("no pose reachable only in collision found")


def test_a_frame_prefix_names_the_base_in_requests_and_answers(kin):
    """A server in /robot1 answers in robot1/base_link and takes poses in it (or with no
    frame); plain base_link names another robot's base there."""
    q = np.array([0.2, -0.3, 0.4, 0.1, 0.5, -0.2])
    req = GetPositionFK.Request(fk_link_names=["tool0"], robot_state=JointState(position=list(q)))
    req.header.frame_id = "robot1/base_link"
    res = compute_fk(kin, req, GetPositionFK.Response(), "robot1/")
    assert res.pose_stamped[0].header.frame_id == "robot1/base_link"
    req.header.frame_id = "base_link"
    error = _refused(lambda *a: compute_fk(*a, "robot1/"), kin, req, GetPositionFK.Response())
    assert error.code == ErrorCodes.FRAME_TRANSFORM_FAILURE and "robot1/base_link" in str(error)
    pose = pose_from_matrix(kin.forward_kinematics(q, "flange"))
    for frame in ("robot1/base_link", ""):
        ik = _ik_request(pose, seed=q)
        ik.pose_stamped.header.frame_id = frame
        res = compute_ik(kin, ik, GetPositionIK.Response(), "robot1/")
        np.testing.assert_allclose(res.solution.position, q, atol=1e-9)
    error = _refused(lambda *a: compute_ik(*a, "robot1/"), kin, _ik_request(pose, seed=q),
                     GetPositionIK.Response())
    assert error.code == ErrorCodes.FRAME_TRANSFORM_FAILURE
    ik = _ik_request(pose, seed=q)
    ik.pose_stamped.header.frame_id = "robot1/base_link"     # the root server's base: base_link
    error = _refused(compute_ik, kin, ik, GetPositionIK.Response())
    assert error.code == ErrorCodes.FRAME_TRANSFORM_FAILURE


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_solution_is_a_failure_never_success(kin, monkeypatch, bad):
    """A solution whose q is not finite (its distance to the seed, computed from q, is
    then not finite either) is answered FAILURE, naming the branch."""
    from kr6_kinematics.ik import IKResult, IKSolution
    good = kin.inverse_kinematics(kin.forward_kinematics(np.array(Q_HOME), "flange"),
                                  None, "flange")
    q = np.array(good.solutions[0].q)
    q[3] = bad
    weights = np.ones(6)
    broken = IKSolution(q, True, good.solutions[0].branch,
                        float(np.sqrt(np.sum((weights * (q - np.array(Q_HOME))) ** 2))),
                        0.0, 0.0)
    monkeypatch.setattr(kin, "inverse_kinematics",
                        lambda *a, **k: IKResult((broken, *good.solutions[1:]), "", 0.0, ()))
    pose = pose_from_matrix(kin.forward_kinematics(np.array(Q_HOME), "flange"))
    with pytest.raises(RequestError) as err:
        compute_ik(kin, _ik_request(pose), GetPositionIK.Response())
    assert err.value.code == ErrorCodes.FAILURE
    assert broken.branch in str(err.value) and "not finite" in str(err.value)
