"""Request handling of /kr6/compute_fk and /kr6/compute_ik (pure of ROS I/O: messages in,
messages out, no rclpy), shared with the MoveIt-typed services.

Joint states may name their joints in any order or not at all (joint_a1..a6 order). Every
bad request raises :class:`RequestError` with an error code and a message saying what
was wrong:

* wrong number of joints, unknown/missing joint, NaN/inf -> INVALID_ROBOT_STATE
* physically absurd joint positions (``robot_state``, ``seed_state``) more than a turn
  outside the joint limits -> INVALID_ROBOT_STATE (refused); positions outside the
  limits by less are answered (FK of an out-of-limit IK solution is a fair question)
* unknown link name -> INVALID_LINK_NAME (FK: base_link, link_1..link_6, flange, tool0
  and every tool frame; IK: link_6, flange, tool0 and every tool frame)
* frame_id other than ``base_link`` or empty -> FRAME_TRANSFORM_FAILURE (with a
  ``frame_prefix``, the server's namespace: ``robot1/base_link``; the answers name that
  frame too)
* quaternion norm off by more than 1e-6, NaN/inf in a pose, a target position more
  than :data:`POSITION_MAX` from the base (physically absurd) -> INVALID_GOAL
* pose out of reach -> NO_IK_SOLUTION; reachable only outside the joint limits ->
  JOINT_LIMITS_VIOLATED (the out-of-limit solutions are still listed when asked for);
  with ``avoid_collisions`` every solution within limits in self-collision ->
  NO_IK_SOLUTION (solutions in self-collision are never listed)
* a non-finite result (pose, solution, distance) is never SUCCESS -> FAILURE
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from kr6_description.model import RobotModel
from kr6_description.poses import InvalidPoseError, position_quaternion_floats
from kr6_description.ros.conversions import (MessageConversionError, absurd_positions,
                                             fill_pose_floats, joint_state_from_arrays,
                                             matrix_from_floats, outside_bounds, pose_floats,
                                             q_from_names_positions)
from kr6_interfaces.msg import ErrorCodes, IKSolution
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from kr6_kinematics.ik import IKResult
from kr6_kinematics.kinematics import Kinematics, UnknownLinkError


#: Largest accepted deviation of a target quaternion's norm from 1.
QUATERNION_NORM_TOLERANCE = 1e-6
#: Largest accepted |x|, |y|, |z| of an IK target (m): the arm reaches about 1.6 m.
POSITION_MAX = 1000.0


class RequestError(Exception):
    """A request that is answered with ``code`` and ``message``."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def check_frame(frame_id: str, base: str, field: str) -> None:
    """RequestError FRAME_TRANSFORM_FAILURE unless ``frame_id`` is ``base`` or empty."""
    if frame_id not in ("", base):
        raise RequestError(ErrorCodes.FRAME_TRANSFORM_FAILURE,
                           f"{field}: frame '{frame_id}' is not '{base}' (no tf here: "
                           f"poses must be given in {base})")


def joint_positions(model: RobotModel, msg: JointState, field: str,
                    allow_empty: bool = False) -> np.ndarray:
    """q (6,) rad of a request's joint state; RequestError if malformed or absurd."""
    return joint_positions_of(model, list(msg.name), list(msg.position), field, allow_empty)


def joint_positions_of(model: RobotModel, names: list[str], positions: list[float],
                       field: str, allow_empty: bool = False) -> np.ndarray:
    """:func:`joint_positions` of a joint state's ``name`` and ``position`` lists."""
    try:
        q = q_from_names_positions(names, positions, model.joint_names, field,
                                   allow_empty=allow_empty)
    except MessageConversionError as exc:
        raise RequestError(ErrorCodes.INVALID_ROBOT_STATE, str(exc)) from None
    absurd = absurd_positions(q, model.q_min, model.q_max, f"{field}.position",
                              model.joint_names)
    if absurd:
        raise RequestError(ErrorCodes.INVALID_ROBOT_STATE,
                           f"{absurd} (physically absurd: refused)")
    return q


def not_finite(what: str) -> RequestError:
    """The FAILURE answer for a non-finite result."""
    return RequestError(ErrorCodes.FAILURE,
                        f"{what} is not finite (NaN or infinity): no answer")


def fk_pose(kin: Kinematics, q: np.ndarray, link: str, frame_prefix: str = "") -> PoseStamped:
    """Pose of ``link`` in base_link (frame ``frame_prefix`` + base_link) at q;
    RequestError for an unknown link or a non-finite pose (header stamp left to the
    caller)."""
    pose = PoseStamped()
    fill_pose_floats(pose.pose, fk_pose_floats(kin, q, link))
    pose.header.frame_id = frame_prefix + kin.model.base_frame
    return pose


def fk_pose_floats(kin: Kinematics, q: np.ndarray, link: str) -> tuple[float, ...]:
    """(x, y, z, qx, qy, qz, qw) (m; quaternion with w >= 0) of ``link`` in base_link at
    q; RequestError for an unknown link or a non-finite pose."""
    try:
        X = kin.forward_kinematics(q, link)
    except UnknownLinkError as exc:
        raise RequestError(ErrorCodes.INVALID_LINK_NAME, str(exc)) from None
    try:
        return position_quaternion_floats(X)
    except InvalidPoseError:
        raise not_finite(f"the pose of {link}") from None


def target_matrix(kin: Kinematics, target: PoseStamped, field: str,
                  frame_prefix: str = "") -> np.ndarray:
    """X (4, 4) of an IK target in base_link (frame ``frame_prefix`` + base_link);
    RequestError for another frame, a malformed pose or an absurd position."""
    return target_matrix_of(kin, target.header.frame_id, pose_floats(target.pose), field,
                            frame_prefix)


def target_matrix_of(kin: Kinematics, frame_id: str, pose: tuple[float, ...], field: str,
                     frame_prefix: str = "") -> np.ndarray:
    """:func:`target_matrix` of a target's frame_id and (x, y, z, qx, qy, qz, qw)."""
    check_frame(frame_id, frame_prefix + kin.model.base_frame, f"{field}.header.frame_id")
    try:
        X = matrix_from_floats(pose, QUATERNION_NORM_TOLERANCE, f"{field}.pose")
    except MessageConversionError as exc:
        raise RequestError(ErrorCodes.INVALID_GOAL, str(exc)) from None
    far = outside_bounds(X[:3, 3], -POSITION_MAX, POSITION_MAX, f"{field}.pose.position",
                         "xyz", "m")
    if far:
        raise RequestError(ErrorCodes.INVALID_GOAL, f"{far} (physically absurd: refused)")
    return X


def solve_ik(kin: Kinematics, X: np.ndarray, seed: np.ndarray, link: str,
             include_out_of_limits: bool = False, avoid_collisions: bool = False) -> IKResult:
    """Every IK solution of ``link`` at X; RequestError for an unknown link or a
    non-finite result (an unreachable pose is a result, not an error)."""
    try:
        result = kin.inverse_kinematics(X, seed, link, include_out_of_limits,
                                        avoid_collisions)
    except UnknownLinkError as exc:
        raise RequestError(ErrorCodes.INVALID_LINK_NAME, str(exc)) from None
    if not math.isfinite(result.out_of_reach_by):
        raise not_finite("the distance out of reach")
    solutions = result.solutions
    if solutions:
        # A solution's distance is the weighted sum of (q - seed)^2 over its six joints,
        # so a NaN or infinite q shows in it: the distances alone tell if all is finite.
        total = sum([s.distance_to_seed for s in solutions])
        if total - total != 0.0:    # NaN or infinity somewhere (or a sum overflowing)
            bad = next((s for s in solutions
                        if not (math.isfinite(s.distance_to_seed) and np.isfinite(s.q).all())),
                       None)
            if bad is not None:
                raise not_finite(f"IK solution {bad.branch}")
    return result


def compute_fk(kin: Kinematics, req: GetPositionFK.Request, res: GetPositionFK.Response,
               frame_prefix: str = "") -> GetPositionFK.Response:
    """Fill the FK response (pure of ROS I/O); base_link is ``frame_prefix`` +
    base_link on the wire."""
    check_frame(req.header.frame_id, frame_prefix + kin.model.base_frame, "header.frame_id")
    q = joint_positions(kin.model, req.robot_state, "robot_state")
    links = list(req.fk_link_names) or [kin.model.tool_frame]
    poses = []
    for link in links:
        pose = fk_pose(kin, q, link, frame_prefix)
        pose.header.stamp = req.header.stamp
        poses.append(pose)
    res.pose_stamped = poses
    res.fk_link_names = links
    return res


def compute_ik(kin: Kinematics, req: GetPositionIK.Request, res: GetPositionIK.Response,
               frame_prefix: str = "") -> GetPositionIK.Response:
    """Fill the IK response (pure of ROS I/O); base_link is ``frame_prefix`` +
    base_link on the wire."""
    model = kin.model
    X = target_matrix(kin, req.pose_stamped, "pose_stamped", frame_prefix)
    seed = joint_positions(model, req.seed_state, "seed_state", allow_empty=True)
    result = solve_ik(kin, X, seed, req.ik_link_name or model.tool_frame,
                      req.include_out_of_limits, req.avoid_collisions)
    res.solutions = [IKSolution(positions=s.q, within_limits=s.within_limits,
                                branch=s.branch, distance_to_seed=s.distance_to_seed)
                     for s in result.solutions]
    if not result.ok:
        code = (ErrorCodes.NO_IK_SOLUTION
                if result.out_of_reach_by > 0 or result.all_in_collision
                else ErrorCodes.JOINT_LIMITS_VIOLATED)
        raise RequestError(code, result.reason)
    res.solution = joint_state_from_arrays(model.joint_names, result.solutions[0].q)
    res.solution.header.stamp = req.pose_stamped.header.stamp
    return res
