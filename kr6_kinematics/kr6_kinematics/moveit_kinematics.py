"""MoveIt's ``/compute_fk`` and ``/compute_ik`` (moveit_msgs/GetPositionFK, GetPositionIK)
over the kr6 core (pure of ROS I/O: messages in, messages out, no rclpy).

Semantics of move_group's kinematics service capability
(moveit_ros/move_group/src/default_capabilities/kinematics_service_capability.cpp),
with the differences a robot-only server without a planning scene or tf needs, each
refused with a code and a reason rather than silently ignored:

FK
  ``fk_link_names`` empty -> INVALID_LINK_NAME (as MoveIt); unknown names are skipped
  and answered INVALID_LINK_NAME, the known ones still posed (as MoveIt). Poses are in
  ``base_link``, stamped now (as MoveIt); ``header.frame_id`` other than ``base_link``
  or empty -> FRAME_TRANSFORM_FAILURE (MoveIt would look it up in tf). ``base_link``
  is the server's ``frame_prefix`` + base_link (``robot1/base_link`` in ``/robot1``),
  in requests and answers.
IK
  ``group_name`` other than ``manipulator`` -> INVALID_GROUP_NAME. ``ik_link_name``
  empty -> ``tool0`` (the group's tip); link_6, flange, tool0 and every tool frame are
  accepted (frames rigidly attached to the tip, as MoveIt), anything else ->
  INVALID_LINK_NAME (MoveIt: NO_IK_SOLUTION after an error log). ``pose_stamped`` (or
  the one entry of ``pose_stamped_vector`` with ``ik_link_names[0]``) in ``base_link``
  or empty, else FRAME_TRANSFORM_FAILURE; more poses than link names ->
  INVALID_LINK_NAME, several poses -> NO_IK_SOLUTION (one tip). A malformed pose (NaN,
  quaternion norm off 1) -> INVALID_GOAL_CONSTRAINTS.
  ``constraints``: joint constraints filter the solutions with MoveIt's
  ``JointConstraint::decide`` (``position - tolerance_below <= q <= position +
  tolerance_above``, a window entirely outside the joint range moved onto the nearer
  bound); a malformed one (unknown joint, negative or non-finite tolerance) and any
  position, orientation or visibility constraint -> INVALID_GOAL_CONSTRAINTS (MoveIt
  skips a malformed one with a warning).
  ``avoid_collisions``: self-collision checking on the URDF's collision geometry with
  the SRDF's disabled pairs; attached collision objects cannot be checked here ->
  COLLISION_CHECKING_UNAVAILABLE.
  ``robot_state.joint_state`` is the seed (names in any order; all six joints, since
  this server keeps no current state; empty -> zeros); multi-DOF joints ->
  INVALID_ROBOT_STATE. ``timeout`` (> 0, full precision; MoveIt reads only its whole
  seconds) bounds the collision checks: none is started after it, except the first.
  The answer is the best solution by kr6's ranking (within limits, closest to the
  seed) that passes; ``solution.joint_state`` holds joint_a1..a6, ``frame_id``
  base_link (as MoveIt's ``robotStateToJointStateMsg``). No solution -> NO_IK_SOLUTION.
Errors carry their reason in ``error_code.message`` (``source`` = :data:`SOURCE`).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from moveit_msgs.msg import Constraints, MoveItErrorCodes, PositionIKRequest
from moveit_msgs.srv import GetPositionFK, GetPositionIK

from kr6_description.model import RobotModel
from kr6_description.ros.conversions import duration_to_seconds, fill_joint_state
from kr6_description.srdf import GROUP
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.kinematics_requests import (RequestError, check_frame, fk_pose,
                                                joint_positions, solve_ik, target_matrix)

#: ``error_code.source`` of every answer.
SOURCE = "kr6 kinematics_server"
_EPS = float(np.finfo(float).eps)
#: MoveIt's slack (2 machine epsilons) on a joint constraint's bounds.
JOINT_CONSTRAINT_SLACK = 2.0 * _EPS


def _robot_state_q(model: RobotModel, state, field: str, allow_empty: bool) -> np.ndarray:
    if state.multi_dof_joint_state.joint_names:
        raise RequestError(MoveItErrorCodes.INVALID_ROBOT_STATE,
                           f"{field}.multi_dof_joint_state: the KR 6-2 has no multi-DOF "
                           f"joint '{state.multi_dof_joint_state.joint_names[0]}'")
    if not allow_empty and not state.joint_state.position:
        raise RequestError(MoveItErrorCodes.INVALID_ROBOT_STATE,
                           f"{field}.joint_state: empty (this server keeps no current "
                           f"state: give the six joint positions)")
    return joint_positions(model, state.joint_state, f"{field}.joint_state", allow_empty)


def compute_fk(kin: Kinematics, req: GetPositionFK.Request, res: GetPositionFK.Response,
               stamp: Time, frame_prefix: str = "") -> GetPositionFK.Response:
    """Fill the FK response; RequestError for a bad request. A request naming some
    unknown links fills the known ones first, then raises INVALID_LINK_NAME."""
    if not req.fk_link_names:
        raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                           "fk_link_names: empty (name the links to pose, e.g. tool0)")
    check_frame(req.header.frame_id, frame_prefix + kin.model.base_frame, "header.frame_id")
    q = _robot_state_q(kin.model, req.robot_state, "robot_state", allow_empty=False)
    poses, links, unknown = [], [], []
    for link in req.fk_link_names:
        try:
            pose = fk_pose(kin, q, link, frame_prefix)
        except RequestError as exc:
            if exc.code != MoveItErrorCodes.INVALID_LINK_NAME:
                raise
            unknown.append(link)
            continue
        pose.header.stamp = stamp
        poses.append(pose)
        links.append(link)
    res.pose_stamped = poses
    res.fk_link_names = links
    if unknown:
        raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                           f"fk_link_names: unknown link(s) {', '.join(unknown)} (known: "
                           f"{', '.join(kin.frame_names)})")
    return res


def joint_constraint_filter(model: RobotModel, constraints: Constraints
                            ) -> Callable[[np.ndarray], bool] | None:
    """q -> bool of the request's joint constraints (None if there are none); raises
    INVALID_GOAL_CONSTRAINTS for any other kind of constraint or a malformed one."""
    for kind in ("position_constraints", "orientation_constraints",
                 "visibility_constraints"):
        if getattr(constraints, kind):
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"constraints.{kind}: not supported here (only joint "
                               f"constraints); refused rather than ignored")
    bounds = []
    for k, jc in enumerate(constraints.joint_constraints):
        field = f"constraints.joint_constraints[{k}]"
        if jc.joint_name not in model.joint_names:
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}.joint_name: unknown joint '{jc.joint_name}' "
                               f"(joints: {', '.join(model.joint_names)})")
        values = (jc.position, jc.tolerance_above, jc.tolerance_below)
        if not all(map(math.isfinite, values)):
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}: position and tolerances must be finite")
        if jc.tolerance_above < 0.0 or jc.tolerance_below < 0.0:
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}: tolerances must not be negative")
        j = model.joint_names.index(jc.joint_name)
        position, above, below = values
        if model.q_min[j] > position + above:
            position, above = float(model.q_min[j]), _EPS
        elif model.q_max[j] < position - below:
            position, below = float(model.q_max[j]), _EPS
        bounds.append((j, position - below - JOINT_CONSTRAINT_SLACK,
                       position + above + JOINT_CONSTRAINT_SLACK))
    if not bounds:
        return None

    def accept(q: np.ndarray) -> bool:
        return all(lo <= q[j] <= hi for j, lo, hi in bounds)
    return accept


def _target(ik: PositionIKRequest):
    """(pose_stamped, link name, field) of the single IK target of the request."""
    vector = ik.pose_stamped_vector
    if not vector:
        return ik.pose_stamped, ik.ik_link_name, "ik_request.pose_stamped"
    if len(vector) == 1:
        link = ik.ik_link_names[0] if ik.ik_link_names else ""
        return vector[0], link, "ik_request.pose_stamped_vector[0]"
    if len(vector) != len(ik.ik_link_names):
        raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                           f"ik_request: {len(vector)} poses for {len(ik.ik_link_names)} "
                           f"ik_link_names")
    raise RequestError(MoveItErrorCodes.NO_IK_SOLUTION,
                       f"ik_request.pose_stamped_vector: {len(vector)} poses, but the KR 6-2 "
                       f"has one tip: give one pose")


def compute_ik(kin: Kinematics, req: GetPositionIK.Request, res: GetPositionIK.Response,
               start: float, frame_prefix: str = "") -> GetPositionIK.Response:
    """Fill the IK response; RequestError for a bad request or no solution. ``start``
    (``time.monotonic()`` s) is when the request arrived (the timeout counts from it)."""
    ik = req.ik_request
    model = kin.model
    if ik.group_name != GROUP:
        raise RequestError(MoveItErrorCodes.INVALID_GROUP_NAME,
                           f"ik_request.group_name: unknown group '{ik.group_name}' "
                           f"(groups: {GROUP})")
    target, link, field = _target(ik)
    if ik.avoid_collisions and ik.robot_state.attached_collision_objects:
        raise RequestError(MoveItErrorCodes.COLLISION_CHECKING_UNAVAILABLE,
                           "ik_request.robot_state.attached_collision_objects: attached "
                           "objects cannot be checked for collision here")
    accept = joint_constraint_filter(model, ik.constraints)
    X = target_matrix(kin, target, field, frame_prefix)
    seed = _robot_state_q(model, ik.robot_state, "ik_request.robot_state", allow_empty=True)
    result = solve_ik(kin, X, seed, link or model.tool_frame)
    timeout = duration_to_seconds(ik.timeout)
    selection = kin.select_solution(result, accept, ik.avoid_collisions,
                                    start + timeout if timeout > 0.0 else None)
    if selection.solution is None:
        raise RequestError(MoveItErrorCodes.NO_IK_SOLUTION, selection.reason)
    state = fill_joint_state(res.solution.joint_state, model.joint_names,
                             selection.solution.q)
    state.header.frame_id = frame_prefix + model.base_frame
    return res


def answer(handler: Callable, kin: Kinematics, req, res, *args) -> tuple[object, str]:
    """Run ``handler`` and set ``res.error_code``: (response, reason; '' on success).

    An unexpected exception is FAILURE with its text (a request never kills the node).
    """
    reason = ""
    try:
        handler(kin, req, res, *args)
        res.error_code.val = MoveItErrorCodes.SUCCESS
    except RequestError as exc:
        res.error_code.val = exc.code
        reason = str(exc)
    except Exception as exc:  # noqa: BLE001 -- a request must never kill the node
        res.error_code.val = MoveItErrorCodes.FAILURE
        reason = f"internal error: {exc!r}"
    res.error_code.message = reason
    res.error_code.source = SOURCE
    return res, reason
