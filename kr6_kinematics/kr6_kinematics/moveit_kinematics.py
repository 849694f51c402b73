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

The answer depends on a few fields of a request only: :class:`FKQuery` and
:class:`IKQuery` hold them (``of`` a message here; kinematics_server's C take reads the
same from moveit_msgs' C struct, :mod:`kr6_kinematics._moveit_io`), and
:class:`FKAnswer` and :class:`IKAnswer` hold an answer (``fill`` writes one into a
response message; the C writes the same into moveit_msgs' C response).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dataclass_field
from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from moveit_msgs.msg import MoveItErrorCodes
from moveit_msgs.srv import GetPositionFK, GetPositionIK

from kr6_description.model import RobotModel
from kr6_description.ros.conversions import (fill_joint_state, fill_pose_floats, pose_floats,
                                             sec_nanosec_to_seconds)
from kr6_description.srdf import GROUP
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.kinematics_requests import (RequestError, check_frame, fk_pose_floats,
                                                joint_positions_of, solve_ik,
                                                target_matrix_of)

#: ``error_code.source`` of every answer.
SOURCE = "kr6 kinematics_server"
_EPS = float(np.finfo(float).eps)
#: MoveIt's slack (2 machine epsilons) on a joint constraint's bounds.
JOINT_CONSTRAINT_SLACK = 2.0 * _EPS

#: A target pose: (header.frame_id, x, y, z, qx, qy, qz, qw).
Target = tuple[str, float, float, float, float, float, float, float]


def _target_of(pose: PoseStamped) -> Target:
    return (pose.header.frame_id, *pose_floats(pose.pose))


@dataclass(frozen=True)
class FKQuery:
    """What a GetPositionFK answer depends on: ``header.frame_id``, ``fk_link_names``,
    ``robot_state``'s multi-DOF joint names and joint_state ``name`` and ``position``."""

    frame_id: str
    link_names: list[str]
    multi_dof_names: list[str]
    joint_names: list[str]
    positions: list[float]

    @classmethod
    def of(cls, req: GetPositionFK.Request) -> FKQuery:
        state = req.robot_state
        return cls(req.header.frame_id, list(req.fk_link_names),
                   list(state.multi_dof_joint_state.joint_names),
                   list(state.joint_state.name), list(state.joint_state.position))


@dataclass(frozen=True)
class IKQuery:
    """What a GetPositionIK answer depends on (fields of ``ik_request``; of the
    constraints other than joint constraints only their numbers)."""

    group_name: str
    avoid_collisions: bool
    attached_objects: int
    multi_dof_names: list[str]
    joint_names: list[str]
    positions: list[float]
    ik_link_name: str
    pose_stamped: Target
    pose_stamped_vector: list[Target]
    ik_link_names: list[str]
    position_constraints: int
    orientation_constraints: int
    visibility_constraints: int
    #: (joint_name, position, tolerance_above, tolerance_below) of each joint constraint.
    joint_constraints: list[tuple[str, float, float, float]]
    timeout_sec: int
    timeout_nanosec: int

    @classmethod
    def of(cls, req: GetPositionIK.Request) -> IKQuery:
        ik = req.ik_request
        state, c = ik.robot_state, ik.constraints
        return cls(ik.group_name, ik.avoid_collisions, len(state.attached_collision_objects),
                   list(state.multi_dof_joint_state.joint_names),
                   list(state.joint_state.name), list(state.joint_state.position),
                   ik.ik_link_name, _target_of(ik.pose_stamped),
                   [_target_of(p) for p in ik.pose_stamped_vector], list(ik.ik_link_names),
                   len(c.position_constraints), len(c.orientation_constraints),
                   len(c.visibility_constraints),
                   [(jc.joint_name, jc.position, jc.tolerance_above, jc.tolerance_below)
                    for jc in c.joint_constraints],
                   ik.timeout.sec, ik.timeout.nanosec)


@dataclass
class FKAnswer:
    """A GetPositionFK answer: error code, and the poses (x, y, z, qx, qy, qz, qw) of
    ``links`` in ``frame_id`` stamped (``stamp_sec``, ``stamp_nanosec``)."""

    val: int = MoveItErrorCodes.SUCCESS
    message: str = ""
    source: str = SOURCE
    frame_id: str = ""
    stamp_sec: int = 0
    stamp_nanosec: int = 0
    links: list[str] = dataclass_field(default_factory=list)
    poses: list[tuple[float, ...]] = dataclass_field(default_factory=list)

    def fill(self, res: GetPositionFK.Response) -> GetPositionFK.Response:
        """Write the answer into ``res``; returns it."""
        poses = []
        for values in self.poses:
            pose = PoseStamped()
            pose.header.frame_id = self.frame_id
            pose.header.stamp.sec, pose.header.stamp.nanosec = self.stamp_sec, self.stamp_nanosec
            fill_pose_floats(pose.pose, values)
            poses.append(pose)
        res.pose_stamped = poses
        res.fk_link_names = list(self.links)
        _fill_error_code(res.error_code, self)
        return res


@dataclass
class IKAnswer:
    """A GetPositionIK answer: error code, and the solution ``q`` of ``joint_names``
    (None: no solution) in ``frame_id``."""

    val: int = MoveItErrorCodes.SUCCESS
    message: str = ""
    source: str = SOURCE
    frame_id: str = ""
    joint_names: tuple[str, ...] = ()
    q: tuple[float, ...] | None = None

    def fill(self, res: GetPositionIK.Response) -> GetPositionIK.Response:
        """Write the answer into ``res``; returns it."""
        if self.q is not None:
            state = fill_joint_state(res.solution.joint_state, self.joint_names,
                                     np.array(self.q, dtype=float))
            state.header.frame_id = self.frame_id
        _fill_error_code(res.error_code, self)
        return res


def _fill_error_code(code: MoveItErrorCodes, answer: FKAnswer | IKAnswer) -> None:
    code.val, code.message, code.source = answer.val, answer.message, answer.source


def _answering(answer: FKAnswer | IKAnswer, solve: Callable[[], None]) -> None:
    """Run ``solve`` (which fills ``answer``); a RequestError becomes its code and reason,
    anything else FAILURE with its text (a request never kills the node)."""
    try:
        solve()
    except RequestError as exc:
        answer.val, answer.message = exc.code, str(exc)
    except Exception as exc:  # noqa: BLE001 -- a request must never kill the node
        answer.val, answer.message = MoveItErrorCodes.FAILURE, f"internal error: {exc!r}"


def _robot_state_q(model: RobotModel, query: FKQuery | IKQuery, field: str,
                   allow_empty: bool) -> np.ndarray:
    if query.multi_dof_names:
        raise RequestError(MoveItErrorCodes.INVALID_ROBOT_STATE,
                           f"{field}.multi_dof_joint_state: the KR 6-2 has no multi-DOF "
                           f"joint '{query.multi_dof_names[0]}'")
    if not allow_empty and not query.positions:
        raise RequestError(MoveItErrorCodes.INVALID_ROBOT_STATE,
                           f"{field}.joint_state: empty (this server keeps no current "
                           f"state: give the six joint positions)")
    return joint_positions_of(model, query.joint_names, query.positions,
                              f"{field}.joint_state", allow_empty)


def fk_answer(kin: Kinematics, query: FKQuery, stamp: tuple[int, int],
              frame_prefix: str = "") -> FKAnswer:
    """The answer to ``query``, poses stamped ``stamp`` (sec, nanosec). A request naming
    some unknown links has the known ones posed and INVALID_LINK_NAME."""
    answer = FKAnswer(frame_id=frame_prefix + kin.model.base_frame, stamp_sec=stamp[0],
                      stamp_nanosec=stamp[1])

    def solve() -> None:
        if not query.link_names:
            raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                               "fk_link_names: empty (name the links to pose, e.g. tool0)")
        check_frame(query.frame_id, answer.frame_id, "header.frame_id")
        q = _robot_state_q(kin.model, query, "robot_state", allow_empty=False)
        poses, links, unknown = [], [], []
        for link in query.link_names:
            try:
                poses.append(fk_pose_floats(kin, q, link))
            except RequestError as exc:
                if exc.code != MoveItErrorCodes.INVALID_LINK_NAME:
                    raise
                unknown.append(link)
                continue
            links.append(link)
        answer.poses, answer.links = poses, links
        if unknown:
            raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                               f"fk_link_names: unknown link(s) {', '.join(unknown)} "
                               f"(known: {', '.join(kin.frame_names)})")
    _answering(answer, solve)
    return answer


def joint_constraint_filter(model: RobotModel, query: IKQuery
                            ) -> Callable[[np.ndarray], bool] | None:
    """q -> bool of the request's joint constraints (None if there are none); raises
    INVALID_GOAL_CONSTRAINTS for any other kind of constraint or a malformed one."""
    for kind in ("position_constraints", "orientation_constraints",
                 "visibility_constraints"):
        if getattr(query, kind):
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"constraints.{kind}: not supported here (only joint "
                               f"constraints); refused rather than ignored")
    bounds = []
    for k, (name, position, above, below) in enumerate(query.joint_constraints):
        field = f"constraints.joint_constraints[{k}]"
        if name not in model.joint_names:
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}.joint_name: unknown joint '{name}' "
                               f"(joints: {', '.join(model.joint_names)})")
        if not all(map(math.isfinite, (position, above, below))):
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}: position and tolerances must be finite")
        if above < 0.0 or below < 0.0:
            raise RequestError(MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS,
                               f"{field}: tolerances must not be negative")
        j = model.joint_names.index(name)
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


def _target(query: IKQuery) -> tuple[Target, str, str]:
    """(target, link name, field) of the single IK target of the request."""
    vector = query.pose_stamped_vector
    if not vector:
        return query.pose_stamped, query.ik_link_name, "ik_request.pose_stamped"
    if len(vector) == 1:
        link = query.ik_link_names[0] if query.ik_link_names else ""
        return vector[0], link, "ik_request.pose_stamped_vector[0]"
    if len(vector) != len(query.ik_link_names):
        raise RequestError(MoveItErrorCodes.INVALID_LINK_NAME,
                           f"ik_request: {len(vector)} poses for {len(query.ik_link_names)} "
                           f"ik_link_names")
    raise RequestError(MoveItErrorCodes.NO_IK_SOLUTION,
                       f"ik_request.pose_stamped_vector: {len(vector)} poses, but the KR 6-2 "
                       f"has one tip: give one pose")


def ik_answer(kin: Kinematics, query: IKQuery, start: float,
              frame_prefix: str = "") -> IKAnswer:
    """The answer to ``query``; ``start`` (``time.monotonic()`` s) is when the request
    arrived (the timeout counts from it)."""
    model = kin.model
    answer = IKAnswer(frame_id=frame_prefix + model.base_frame)

    def solve() -> None:
        if query.group_name != GROUP:
            raise RequestError(MoveItErrorCodes.INVALID_GROUP_NAME,
                               f"ik_request.group_name: unknown group '{query.group_name}' "
                               f"(groups: {GROUP})")
        (frame_id, *pose), link, field = _target(query)
        if query.avoid_collisions and query.attached_objects:
            raise RequestError(MoveItErrorCodes.COLLISION_CHECKING_UNAVAILABLE,
                               "ik_request.robot_state.attached_collision_objects: attached "
                               "objects cannot be checked for collision here")
        accept = joint_constraint_filter(model, query)
        X = target_matrix_of(kin, frame_id, pose, field, frame_prefix)
        seed = _robot_state_q(model, query, "ik_request.robot_state", allow_empty=True)
        result = solve_ik(kin, X, seed, link or model.tool_frame)
        timeout = sec_nanosec_to_seconds(query.timeout_sec, query.timeout_nanosec)
        selection = kin.select_solution(result, accept, query.avoid_collisions,
                                        start + timeout if timeout > 0.0 else None)
        if selection.solution is None:
            raise RequestError(MoveItErrorCodes.NO_IK_SOLUTION, selection.reason)
        answer.joint_names = model.joint_names
        answer.q = tuple(selection.solution.q.tolist())
    _answering(answer, solve)
    return answer


def compute_fk(kin: Kinematics, req: GetPositionFK.Request, res: GetPositionFK.Response,
               stamp: Time, frame_prefix: str = "") -> tuple[GetPositionFK.Response, str]:
    """Answer a GetPositionFK message in ``res``: (res, reason; '' on success)."""
    answer = fk_answer(kin, FKQuery.of(req), (stamp.sec, stamp.nanosec), frame_prefix)
    return answer.fill(res), answer.message


def compute_ik(kin: Kinematics, req: GetPositionIK.Request, res: GetPositionIK.Response,
               start: float, frame_prefix: str = "") -> tuple[GetPositionIK.Response, str]:
    """Answer a GetPositionIK message in ``res``: (res, reason; '' on success)."""
    answer = ik_answer(kin, IKQuery.of(req), start, frame_prefix)
    return answer.fill(res), answer.message
