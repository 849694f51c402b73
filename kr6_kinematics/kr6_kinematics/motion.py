"""Motion planning core: PTP / LIN / CIRC segments to a sampled, jerk-limited joint trajectory.

Pure numpy + ruckig, no ROS. :class:`MotionPlanner` turns a program of
:class:`MotionSegment` (the Python mirror of ``kr6_interfaces/MotionSegment``) into a
:class:`MotionPlan` sampled every ``dt`` (default 4 ms, 250 Hz). Units SI, angles rad,
poses ``X_BT`` of tool0 T in base_link B (4x4, m). This module validates the program,
resolves each target and hands the work to one module per concern:

* **PTP** (KRL PTP / RAPID MoveJ, :mod:`kr6_kinematics.motion_ptp`): one ruckig
  state-to-state profile, all six axes time-synchronised, within ``v_max *
  velocity_scaling``, ``a_max * acceleration_scaling`` and ``j_max *
  acceleration_scaling``; from any current (q, v, a), so it also serves preemption. A pose
  target goes through the closed-form IK (the solution within limits closest to the
  start, joint-weighted).
* **LIN / CIRC** (MoveL / MoveC, :mod:`kr6_kinematics.motion_cartesian`): tool0 follows
  the line / the circle through start, via and end, the orientation slerped start to end
  (:mod:`kr6_kinematics.motion_path`); the path is timed under the Cartesian limits and
  slowed until every joint respects its limits.
* **Blending** (``blend_radius`` > 0, like RAPID zN / KRL C_DIS,
  :mod:`kr6_kinematics.motion_blend`): the corner replaced by a joint-space ruckig
  profile that stays within the radius of it, or run fine.
* **Assembly** (:mod:`kr6_kinematics.motion_assembly`): pieces and blends joined into
  one plan, later segments shifted in time.

Errors are :class:`MotionPlanningError` with ``code`` one of :data:`ERROR_CODES` (the
names of ``kr6_interfaces/ErrorCodes``) and a message naming the segment and the
offending point; nothing is planned partially. The program and plan types live in
:mod:`kr6_kinematics.motion_types` and are re-exported here.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from ruckig import InputParameter

from kr6_description.poses import InvalidPoseError, check_pose
from kr6_kinematics.jacobian import ELBOW_THRESHOLD, SHOULDER_THRESHOLD, WRIST_THRESHOLD
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_assembly import assemble
from kr6_kinematics.motion_blend import Blender
from kr6_kinematics.motion_cartesian import (CARTESIAN_ACCELERATION_TIME, CARTESIAN_JERK_TIME,
                                             ORIENTATION_SPEED, CartesianTiming)
from kr6_kinematics.motion_path import CartesianPath, PathError
from kr6_kinematics.motion_profile import ProfileError, calculate
from kr6_kinematics.motion_ptp import ptp_input, ptp_piece, stop_piece
from kr6_kinematics.motion_types import (DEFAULT_DT, ERROR_CODES, LIMIT_TOLERANCE, JointLimits,
                                         MotionPlan, MotionPlanningError, MotionSegment, Piece,
                                         PlannedSegment, SegmentType, path_deviation,
                                         xyz_text)

__all__ = ["DEFAULT_DT", "ERROR_CODES", "MotionPlan", "MotionPlanner", "MotionPlanningError",
           "MotionSegment", "PlannedSegment", "SegmentType", "path_deviation"]

#: How far (rad) the start state of a program may lie outside the joint limits (a measured
#: state of the simulated robot may overshoot them by rounding).
START_TOLERANCE = 1e-6


class MotionPlanner:
    """Plans programs of :class:`MotionSegment` for one robot + tool (``kinematics``).

    ``dt`` (s) the sampling / streaming period; ``cartesian_acceleration`` (m/s^2) and
    ``cartesian_jerk`` (m/s^3) the path limits at scaling 1 (default: the model's
    Cartesian speed limit over :data:`CARTESIAN_ACCELERATION_TIME`, then over
    :data:`CARTESIAN_JERK_TIME`); ``orientation_speed`` (rad/s) the reorientation rate at
    the Cartesian speed limit; ``*_threshold`` the singularity distances (rad, m, rad)
    within which a LIN/CIRC is rejected (defaults of
    :meth:`Kinematics.singularities`).
    """

    def __init__(self, kinematics: Kinematics | None = None, dt: float = DEFAULT_DT, *,
                 cartesian_acceleration: float | None = None,
                 cartesian_jerk: float | None = None,
                 orientation_speed: float = ORIENTATION_SPEED,
                 wrist_threshold: float = WRIST_THRESHOLD,
                 shoulder_threshold: float = SHOULDER_THRESHOLD,
                 elbow_threshold: float = ELBOW_THRESHOLD) -> None:
        self.kinematics = Kinematics() if kinematics is None else kinematics
        model = self.kinematics.model
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt: expected a positive period in s, got {dt!r}")
        self.dt = float(dt)
        self.model = model
        self.q_min = np.asarray(model.q_min, dtype=float)
        self.q_max = np.asarray(model.q_max, dtype=float)
        self.v_max = np.asarray(model.v_max, dtype=float)
        self.a_max = np.asarray(model.a_max, dtype=float)
        self.j_max = np.asarray(model.j_max, dtype=float)
        self.cartesian_v_max = float(model.cartesian_v_max)
        self.cartesian_acceleration = (self.cartesian_v_max / CARTESIAN_ACCELERATION_TIME
                                       if cartesian_acceleration is None
                                       else float(cartesian_acceleration))
        self.cartesian_jerk = (self.cartesian_acceleration / CARTESIAN_JERK_TIME
                               if cartesian_jerk is None else float(cartesian_jerk))
        self.orientation_radius = self.cartesian_v_max / float(orientation_speed)
        self.wrist_threshold = float(wrist_threshold)
        self.shoulder_threshold = float(shoulder_threshold)
        self.elbow_threshold = float(elbow_threshold)
        self._cartesian = CartesianTiming(self.kinematics, self.dt, self.cartesian_acceleration,
                                          self.cartesian_jerk, self.wrist_threshold,
                                          self.shoulder_threshold, self.elbow_threshold)
        self._blender = Blender(self.kinematics, self.dt)

    # -- public API --------------------------------------------------------------------

    def ptp_input(self, q_start: np.ndarray, q_goal: np.ndarray,
                  v_start: np.ndarray | None = None, a_start: np.ndarray | None = None,
                  velocity_scaling: float = 1.0,
                  acceleration_scaling: float = 1.0) -> InputParameter:
        """The ruckig ``InputParameter`` a PTP from (q, v, a) to q_goal (at rest) uses."""
        zero = np.zeros(6)
        return ptp_input(q_start, zero if v_start is None else v_start,
                         zero if a_start is None else a_start, q_goal,
                         (self.v_max * velocity_scaling, self.a_max * acceleration_scaling,
                          self.j_max * acceleration_scaling))

    def ptp_duration(self, q_start: np.ndarray, q_goal: np.ndarray,
                     v_start: np.ndarray | None = None, a_start: np.ndarray | None = None,
                     velocity_scaling: float = 1.0, acceleration_scaling: float = 1.0) -> float:
        """Duration (s) of the PTP :meth:`ptp_input` describes (ruckig's own ``calculate``)."""
        inp = self.ptp_input(q_start, q_goal, v_start, a_start, velocity_scaling,
                             acceleration_scaling)
        try:
            return calculate(inp).duration
        except ProfileError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"PTP: {exc}") from None

    def plan(self, segments: Sequence[MotionSegment], q_start: np.ndarray,
             v_start: np.ndarray | None = None,
             a_start: np.ndarray | None = None) -> MotionPlan:
        """Plan a program from the state (q, v, a) (rad, rad/s, rad/s^2; v, a default 0).

        A non-zero start velocity/acceleration needs a PTP first segment (preemption).
        Raises :class:`MotionPlanningError` before anything is sampled.
        """
        q0 = self._state(q_start, "q_start")
        v0 = np.zeros(6) if v_start is None else self._state(v_start, "v_start")
        a0 = np.zeros(6) if a_start is None else self._state(a_start, "a_start")
        if not np.all((q0 >= self.q_min - START_TOLERANCE) & (q0 <= self.q_max + START_TOLERANCE)):
            raise MotionPlanningError("JOINT_LIMITS_VIOLATED",
                                      f"start state {np.round(q0, 6).tolist()} rad is outside "
                                      f"the joint limits")
        if len(segments) == 0:
            raise MotionPlanningError("INVALID_GOAL", "the program has no segments")
        pieces: list[Piece] = []
        q, v, a = q0, v0, a0
        for k, segment in enumerate(segments):
            piece = self._plan_segment(k, segment, q, v, a)
            pieces.append(piece)
            q, v, a = piece.q[-1], np.zeros(6), np.zeros(6)
        return assemble(pieces, self._blender.blends(pieces), self.dt, self.kinematics)

    def plan_stop(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None,
                  acceleration_scaling: float = 1.0) -> MotionPlan:
        """Jerk-limited stop from (q, v, a): ruckig velocity interface to v = 0, a = 0.

        Within ``a_max``, ``j_max`` (times ``acceleration_scaling``); one PTP-typed
        segment, no programmed path.
        """
        q0 = self._state(q, "q")
        v0 = self._state(v, "v")
        a0 = np.zeros(6) if a is None else self._state(a, "a")
        scaling = self._scaling(acceleration_scaling, "acceleration_scaling", 0)
        piece = stop_piece(q0, v0, a0, (self.v_max, self.a_max * scaling,
                                        self.j_max * scaling), self.dt)
        return assemble([piece], [None], self.dt, self.kinematics)

    # -- validation --------------------------------------------------------------------

    @staticmethod
    def _state(x: np.ndarray, what: str) -> np.ndarray:
        try:
            array = np.array(x, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise MotionPlanningError("INVALID_GOAL", f"{what}: not a numeric vector") from None
        if array.shape != (6,) or not np.all(np.isfinite(array)):
            raise MotionPlanningError("INVALID_GOAL",
                                      f"{what}: expected 6 finite values, got {x!r}")
        return array

    @staticmethod
    def _scaling(value: float, what: str, k: int | None) -> float:
        where = f"segment {k}: " if k is not None else ""
        value = float(value)
        if not math.isfinite(value) or value < 0.0 or value > 1.0:
            raise MotionPlanningError("INVALID_GOAL",
                                      f"{where}{what} = {value!r} is not in (0, 1]", k)
        return 1.0 if value == 0.0 else value

    def _pose(self, X: np.ndarray | None, k: int, name: str) -> np.ndarray:
        if X is None:
            raise MotionPlanningError("INVALID_GOAL", f"segment {k} ({name}): no target pose", k)
        try:
            return check_pose(np.array(X, dtype=float))
        except InvalidPoseError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"segment {k} ({name}): {exc}", k) from None

    # -- single segments ---------------------------------------------------------------

    def _plan_segment(self, k: int, segment: MotionSegment, q0: np.ndarray, v0: np.ndarray,
                      a0: np.ndarray) -> Piece:
        try:
            kind = SegmentType(int(segment.type))
        except ValueError:
            raise MotionPlanningError("INVALID_GOAL",
                                      f"segment {k}: unknown type {segment.type!r}", k) from None
        vs = self._scaling(segment.velocity_scaling, "velocity_scaling", k)
        acs = self._scaling(segment.acceleration_scaling, "acceleration_scaling", k)
        blend = float(segment.blend_radius)
        if not (math.isfinite(blend) and blend >= 0.0):
            raise MotionPlanningError("INVALID_GOAL",
                                      f"segment {k}: blend_radius = {blend!r} m is negative", k)
        limits = (self.v_max * vs, self.a_max * acs, self.j_max * acs)
        if kind == SegmentType.PTP:
            return self._plan_ptp(k, segment, q0, v0, a0, limits, blend)
        if np.any(v0 != 0.0) or np.any(a0 != 0.0):
            raise MotionPlanningError(
                "INVALID_GOAL", f"segment {k} ({kind.name}): a Cartesian motion must start at "
                                f"rest; stop first or start with a PTP", k)
        speed = float(segment.cartesian_velocity)
        if not math.isfinite(speed) or speed < 0.0 or speed > self.cartesian_v_max * (1 + 1e-12):
            raise MotionPlanningError(
                "INVALID_GOAL", f"segment {k} ({kind.name}): cartesian_velocity = {speed!r} m/s "
                                f"is not in (0, {self.cartesian_v_max:g}]", k)
        speed = self.cartesian_v_max if speed == 0.0 else speed
        X_goal = self._pose(segment.X_BT, k, kind.name)
        X_start = self.kinematics.forward_kinematics(q0)
        try:
            if kind == SegmentType.LIN:
                path = CartesianPath.line(X_start, X_goal, self.orientation_radius)
            else:
                if segment.p_via is None:
                    raise PathError("no via point")
                p_via = np.array(segment.p_via, dtype=float).reshape(-1)
                if p_via.shape != (3,) or not np.all(np.isfinite(p_via)):
                    raise PathError(f"via point: expected 3 finite values, got {segment.p_via!r}")
                path = CartesianPath.circle(X_start, p_via, X_goal, self.orientation_radius)
        except PathError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"segment {k} ({kind.name}): {exc}",
                                      k) from None
        return self._cartesian.plan(k, kind, path, q0, speed, acs, limits, blend)

    def _plan_ptp(self, k: int, segment: MotionSegment, q0: np.ndarray, v0: np.ndarray,
                  a0: np.ndarray, limits: JointLimits, blend: float) -> Piece:
        names = self.model.joint_names
        if segment.joint_target is not None and len(np.atleast_1d(segment.joint_target)):
            q1 = self._state(segment.joint_target, f"segment {k} (PTP): joint_target")
            bad = np.flatnonzero((q1 < self.q_min - LIMIT_TOLERANCE)
                                 | (q1 > self.q_max + LIMIT_TOLERANCE))
            if bad.size:
                j = bad[0]
                raise MotionPlanningError(
                    "JOINT_LIMITS_VIOLATED",
                    f"segment {k} (PTP): joint target {names[j]} = {math.degrees(q1[j]):.2f} deg "
                    f"is outside [{math.degrees(self.q_min[j]):.1f}, "
                    f"{math.degrees(self.q_max[j]):.1f}] deg", k)
        else:
            X_goal = self._pose(segment.X_BT, k, "PTP")
            result = self.kinematics.inverse_kinematics(X_goal, seed=q0)
            if not result.ok:
                raise MotionPlanningError(
                    "NO_IK_SOLUTION",
                    f"segment {k} (PTP): target p_BT = {xyz_text(X_goal[:3, 3])}: "
                    f"{result.reason}", k)
            q1 = np.array(result.solutions[0].q)
        return ptp_piece(k, q0, v0, a0, q1, limits, blend, self.dt)
