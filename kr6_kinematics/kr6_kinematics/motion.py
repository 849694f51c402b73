"""Motion planning core: PTP / LIN / CIRC segments to a sampled, jerk-limited joint trajectory.

Pure numpy + ruckig, no ROS. :class:`MotionPlanner` turns a program of
:class:`MotionSegment` (the Python mirror of ``kr6_interfaces/MotionSegment``) into a
:class:`MotionPlan` sampled every ``dt`` (default 4 ms, 250 Hz). Units SI, angles rad,
poses ``X_BT`` of tool0 T in base_link B (4x4, m).

* **PTP** (KRL PTP / RAPID MoveJ): one ruckig state-to-state profile, all six axes
  time-synchronised, within ``v_max * velocity_scaling``, ``a_max * acceleration_scaling``
  and ``j_max * acceleration_scaling``; from any current (q, v, a), so it also serves
  preemption. A pose target goes through the closed-form IK (the solution within limits
  closest to the start, joint-weighted).
* **LIN / CIRC** (MoveL / MoveC): tool0 follows the line / the circle through start,
  via and end, the orientation is slerped start to end (:mod:`kr6_kinematics.motion_path`).
  The path parameter s (m, arc length or the equivalent length of a reorientation) is
  timed by a 1-DoF ruckig profile under the Cartesian limits (``cartesian_velocity``;
  :data:`CARTESIAN_ACCELERATION_TIME`, :data:`CARTESIAN_JERK_TIME`) and then slowed
  segment-wise until every joint respects its limits, with
  ``q' = J^-1 dX/ds`` (IK on one branch), q'' and q''' by finite differences on a
  :data:`GRID_STEP` grid and ``v = q' s.``, ``a = q' s.. + q'' s.^2``,
  ``j = q' s... + 3 q'' s. s.. + q''' s.^3``. The final samples come from the exact IK
  at every period and are checked again (values and finite differences).
* **Blending** (``blend_radius`` > 0, like RAPID zN / KRL C_DIS): between the time the
  TCP enters the sphere of that radius around the corner and the time it leaves it on
  the next segment, both fine segments are replaced by one ruckig joint-space
  state-to-state profile (position, velocity and acceleration continuous, limits
  guaranteed by ruckig); accepted when every blend sample stays within the radius of
  the corner (so also within it of both programmed paths) and within the joint limits,
  otherwise the radius is halved (:data:`BLEND_ATTEMPTS` tries in all) and finally the
  corner is run fine. The radius is capped at half of either segment's TCP path length;
  later segments are shifted in time.

Errors are :class:`MotionPlanningError` with ``code`` one of :data:`ERROR_CODES` (the
names of ``kr6_interfaces/ErrorCodes``) and a message naming the segment and the
offending point; nothing is planned partially. The program and plan types live in
:mod:`kr6_kinematics.motion_types` and are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from ruckig import InputParameter, Trajectory

from kr6_kinematics.jacobian import ELBOW_THRESHOLD, SHOULDER_THRESHOLD, WRIST_THRESHOLD
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_path import CartesianPath, PathError
from kr6_kinematics.motion_profile import (ProfileError, calculate, make_input,
                                           make_stop_input, sample, sample_grid)
from kr6_kinematics.motion_types import (DEFAULT_DT, ERROR_CODES, MotionPlan,
                                         MotionPlanningError, MotionSegment, PlannedSegment,
                                         SegmentType, deviation_from_paths, path_deviation)
from kr6_description.poses import InvalidPoseError, check_pose, wrap_angle

__all__ = ["DEFAULT_DT", "ERROR_CODES", "MotionPlan", "MotionPlanner", "MotionPlanningError",
           "MotionSegment", "PlannedSegment", "SegmentType", "path_deviation"]

#: Cartesian acceleration limit = cartesian_velocity limit / this time (s): 1 m/s -> 10 m/s^2,
#: the model's joint acceleration time (a_max = v_max / 0.1 s) applied to the TCP.
CARTESIAN_ACCELERATION_TIME = 0.1
#: Cartesian jerk limit = acceleration limit / this time (s): 10 m/s^2 -> 200 m/s^3, the
#: model's jerk time (j_max = a_max / 0.05 s).
CARTESIAN_JERK_TIME = 0.05
#: Tool reorientation rate (rad/s) at the model's Cartesian speed limit (KUKA $VEL.ORI1
#: default 200 deg/s); the equivalent length of a reorientation is
#: ``theta * cartesian_v_max / ORIENTATION_SPEED``.
ORIENTATION_SPEED = math.radians(200.0)
#: Spacing (m of s) of the geometry grid on which q(s) and its derivatives are estimated.
GRID_STEP = 0.004
#: Largest joint rate per path length |dq/ds| (rad/m) accepted on a LIN/CIRC: beyond it
#: the joint speeds blow up (a singularity is being passed) and the segment is rejected.
MAX_JOINT_PATH_RATE = 25.0
#: LIN/CIRC samples are timed to this fraction of the joint limits before the exact check.
TIMING_MARGIN = 0.98
#: Iterations of the LIN/CIRC slow-down (per-limit scaling first, then uniform time scaling).
SLOWDOWN_ITERATIONS = 12
#: Extra relative reduction of a path limit that is slowed down (converges in few steps).
SLOWDOWN_STEP = 0.01
#: Halvings of a blend radius tried before a corner is run fine.
BLEND_ATTEMPTS = 4
#: Tolerances: joint positions (rad) at the limits, blend distance (m), zero length (m).
LIMIT_TOLERANCE = 1e-9
BLEND_TOLERANCE = 1e-9
LENGTH_TOLERANCE = 1e-9
#: How far (rad) the start state of a program may lie outside the joint limits (a measured
#: state of the simulated robot may overshoot them by rounding).
START_TOLERANCE = 1e-6


@dataclass
class _Piece:
    """One segment planned fine on its own time grid ``k dt`` (k = 0 .. n-1)."""

    index: int
    type: SegmentType
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    duration: float
    limits: tuple[np.ndarray, np.ndarray, np.ndarray]
    blend_requested: float
    path: CartesianPath | None = None
    p_BT: np.ndarray | None = None
    path_speed: float = math.nan
    slowed: bool = False


@dataclass
class _Blend:
    """A blend from sample ``i_in`` of one piece to sample ``i_out`` of the next."""

    radius: float
    i_in: int
    i_out: int
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


@dataclass
class _Grid:
    """q(s) and its s-derivatives on the geometry grid of a LIN/CIRC."""

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    branch: int


def _interp_rows(x: np.ndarray, Y: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of the rows of Y (n, m) at xi (N,): (N, m)."""
    i = np.clip(np.searchsorted(x, xi, side="right") - 1, 0, len(x) - 2)
    w = ((xi - x[i]) / (x[i + 1] - x[i]))[:, None]
    return (1.0 - w) * Y[i] + w * Y[i + 1]


def _end_at_rest(*rates: np.ndarray) -> None:
    """Zero the last row of each array (the end state, at rest up to ruckig's rounding)."""
    for x in rates:
        x[-1] = 0.0


def _xyz(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in p) + ") m"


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

    # -- public API --------------------------------------------------------------------

    def ptp_input(self, q_start: np.ndarray, q_goal: np.ndarray,
                  v_start: np.ndarray | None = None, a_start: np.ndarray | None = None,
                  velocity_scaling: float = 1.0,
                  acceleration_scaling: float = 1.0) -> InputParameter:
        """The ruckig ``InputParameter`` a PTP from (q, v, a) to q_goal (at rest) uses."""
        zero = np.zeros(6)
        return make_input(q_start, zero if v_start is None else v_start,
                          zero if a_start is None else a_start, q_goal, None, None,
                          self.v_max * velocity_scaling, self.a_max * acceleration_scaling,
                          self.j_max * acceleration_scaling)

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
        pieces: list[_Piece] = []
        q, v, a = q0, v0, a0
        for k, segment in enumerate(segments):
            piece = self._plan_segment(k, segment, q, v, a)
            pieces.append(piece)
            q, v, a = piece.q[-1], np.zeros(6), np.zeros(6)
        blends = self._blends(pieces)
        return self._assemble(pieces, blends)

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
        a_lim, j_lim = self.a_max * scaling, self.j_max * scaling
        try:
            traj = calculate(make_stop_input(q0, v0, a0, a_lim, j_lim))
            _, qs, vs, accs, js = sample_grid(traj, self.dt)
        except ProfileError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"stop: {exc}") from None
        _end_at_rest(vs, accs, js)
        piece = _Piece(0, SegmentType.PTP, qs, vs, accs, js, traj.duration,
                       (self.v_max, a_lim, j_lim), 0.0)
        return self._assemble([piece], [None])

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
                      a0: np.ndarray) -> _Piece:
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
        return self._plan_cartesian(k, kind, path, q0, speed, acs, limits, blend)

    def _plan_ptp(self, k: int, segment: MotionSegment, q0: np.ndarray, v0: np.ndarray,
                  a0: np.ndarray, limits: tuple, blend: float) -> _Piece:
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
                    "NO_IK_SOLUTION", f"segment {k} (PTP): target p_BT = {_xyz(X_goal[:3, 3])}: "
                                      f"{result.reason}", k)
            q1 = np.array(result.solutions[0].q)
        inp = make_input(q0, v0, a0, q1, None, None, *limits)
        try:
            traj = calculate(inp)
            _, q, v, a, j = sample_grid(traj, self.dt)
        except ProfileError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"segment {k} (PTP): {exc}", k) from None
        q[-1] = q1
        _end_at_rest(v, a, j)
        return _Piece(k, SegmentType.PTP, q, v, a, j, traj.duration, limits, blend)

    # -- LIN / CIRC --------------------------------------------------------------------

    def _fail_at(self, code: str, k: int, kind: SegmentType, path: CartesianPath, s: float,
                 what: str) -> MotionPlanningError:
        p = path.positions(np.array([s]))[0]
        fraction = s / path.length if path.length > 0 else 0.0
        return MotionPlanningError(
            code, f"segment {k} ({kind.name}): {what} at s = {s:.4f} m "
                  f"({100 * fraction:.1f} % along), p_BT = {_xyz(p)}", k)

    def _ik_chain(self, path: CartesianPath, s: np.ndarray, q_ref: np.ndarray,
                  branch: int | None) -> tuple[np.ndarray, int, np.ndarray, int, bool]:
        """IK along ``s`` on one branch, unwrapped to follow ``q_ref``.

        ``q_ref`` is the start configuration (6,) (then the branch is the one of q_ref at
        s[0] and the chain is unwrapped sample to sample) or per-sample references (N, 6)
        with the ``branch`` to use. Returns (q (N, 6), branch, reachable (N,), index of the
        first sample whose closest IK solution to its predecessor is on another branch
        (or N), whether any branch reaches the last pose).
        """
        result = self.kinematics.inverse_kinematics_batch(path.poses(s), seed=q_ref)
        Q = result.q
        if branch is None:
            start = np.max(np.abs(wrap_angle(Q[0] - q_ref)), axis=1)
            branch = int(np.argmin(np.where(np.isnan(start), np.inf, start)))
        chain = Q[:, branch, :]
        reachable = result.reachable[:, branch]
        switch = len(s)
        if q_ref.ndim == 1:
            first = q_ref + wrap_angle(chain[0] - q_ref)
            steps = np.cumsum(wrap_angle(chain[1:] - chain[:-1]), axis=0)
            chain = np.vstack([first, first + steps])
            others = np.max(np.abs(wrap_angle(Q[1:] - chain[:-1, None, :])), axis=2)
            others = np.where(np.isnan(others), np.inf, others)
            changed = np.flatnonzero(others[:, branch] > np.min(others, axis=1) + 1e-9)
            if changed.size:
                switch = int(changed[0]) + 1
        else:
            chain = q_ref + wrap_angle(chain - q_ref)
        return chain, branch, reachable, switch, bool(np.any(result.reachable[-1]))

    def _limit_violation(self, Q: np.ndarray) -> tuple[int, str]:
        """(first sample outside the joint limits or N, description)."""
        low = Q < self.q_min - LIMIT_TOLERANCE
        high = Q > self.q_max + LIMIT_TOLERANCE
        bad = np.flatnonzero(np.any(low | high, axis=1))
        if not bad.size:
            return len(Q), ""
        i = int(bad[0])
        j = int(np.flatnonzero(low[i] | high[i])[0])
        return i, (f"{self.model.joint_names[j]} would reach {math.degrees(Q[i, j]):.2f} deg "
                   f"outside [{math.degrees(self.q_min[j]):.1f}, "
                   f"{math.degrees(self.q_max[j]):.1f}] deg")

    def _joint_rates(self, Q: np.ndarray, path: CartesianPath, s: np.ndarray) -> np.ndarray:
        """dq/ds (N, 6) = J^-1 dX/ds (rad/m)."""
        return np.linalg.solve(self.kinematics.jacobian_batch(Q), path.twist_rates(s)[:, :, None])[:, :, 0]

    def _singularity(self, Q: np.ndarray) -> tuple[int, str]:
        """(first sample within a singularity threshold or N, description).

        Distances as :class:`~kr6_kinematics.jacobian.SingularityReport`
        (:meth:`Kinematics.singularity_distances`).
        """
        wrist, shoulder, elbow = self.kinematics.singularity_distances(Q).T
        found = (len(Q), "")
        for name, distance, threshold, unit in (
                ("wrist", wrist, self.wrist_threshold, "rad"),
                ("shoulder (A1 axis)", shoulder, self.shoulder_threshold, "m"),
                ("elbow", elbow, self.elbow_threshold, "rad")):
            bad = np.flatnonzero(distance <= threshold)
            if bad.size and bad[0] < found[0]:
                i = int(bad[0])
                found = (i, f"the path comes within {distance[i]:.4f} {unit} of the {name} "
                            f"singularity (threshold {threshold:g} {unit})")
        return found

    def _grid(self, k: int, kind: SegmentType, path: CartesianPath, q0: np.ndarray) -> _Grid:
        """q(s), q', q'', q''' on the geometry grid; rejects the segment at its first problem.

        Problems, earliest along the path first: out of the workspace (NO_IK_SOLUTION),
        near a singularity, an IK branch change or a joint-rate blow-up (INVALID_GOAL),
        outside the joint limits (JOINT_LIMITS_VIOLATED).
        """
        n = max(int(math.ceil(path.length / GRID_STEP)), 8) + 1
        s = np.linspace(0.0, path.length, n)
        Q, branch, reachable, switch, target = self._ik_chain(path, s, q0, None)
        if not target:
            raise self._fail_at("NO_IK_SOLUTION", k, kind, path, path.length,
                                "the target pose is out of reach")
        end = int(np.argmin(reachable)) if not np.all(reachable) else n
        problems = [(n, "", "")]
        if end < n:
            problems.append((end, "NO_IK_SOLUTION", "the path leaves the workspace"))
        singular, text = self._singularity(Q[:end])
        problems.append((singular, "INVALID_GOAL", text))
        problems.append((switch, "INVALID_GOAL",
                         "the IK changes branch (a singularity is crossed)"))
        limit, text = self._limit_violation(Q[:end])
        problems.append((limit, "JOINT_LIMITS_VIOLATED", text))
        last = min(end, switch, singular)
        dq = self._joint_rates(Q[:last], path, s[:last])
        rate = np.max(np.abs(dq), axis=1)
        step = np.max(np.abs(np.diff(Q[:last], axis=0)), axis=1) / np.diff(s[:last])
        rate[1:] = np.maximum(rate[1:], step)
        fast = np.flatnonzero(rate > MAX_JOINT_PATH_RATE)
        if fast.size:
            i = int(fast[0])
            problems.append((i, "INVALID_GOAL",
                             f"the joint rates blow up near a singularity (|dq/ds| = "
                             f"{rate[i]:.1f} rad/m > {MAX_JOINT_PATH_RATE:g})"))
        i, code, text = min(problems, key=lambda p: p[0])
        if i < n:
            raise self._fail_at(code, k, kind, path, float(s[i]), text)
        Q = np.clip(Q, self.q_min, self.q_max)
        ddq = np.gradient(dq, s, axis=0, edge_order=2)
        dddq = np.gradient(ddq, s, axis=0, edge_order=2)
        return _Grid(s, Q, dq, ddq, dddq, branch)

    @staticmethod
    def _joint_motion(dq: np.ndarray, ddq: np.ndarray, dddq: np.ndarray, sd: np.ndarray,
                      sdd: np.ndarray, sddd: np.ndarray) -> tuple[np.ndarray, ...]:
        """Chain rule: joint v, a, j (N, 6) from q', q'', q''' and the path profile."""
        sd, sdd, sddd = sd[:, None], sdd[:, None], sddd[:, None]
        v = dq * sd
        a = dq * sdd + ddq * sd ** 2
        j = dq * sddd + 3.0 * ddq * sd * sdd + dddq * sd ** 3
        return v, a, j

    def _path_profile(self, length: float, limits: tuple[float, float, float]
                      ) -> tuple[Trajectory, tuple[np.ndarray, ...]]:
        traj = calculate(make_input([0.0], [0.0], [0.0], [length], None, None,
                                    [limits[0]], [limits[1]], [limits[2]]))
        _, s, sd, sdd, sddd = sample_grid(traj, self.dt)
        return traj, (s[:, 0], sd[:, 0], sdd[:, 0], sddd[:, 0])

    def _ratios(self, v: np.ndarray, a: np.ndarray, j: np.ndarray, limits: tuple,
                finite_differences: bool) -> np.ndarray:
        """Largest |v|, |a|, |j| over the joint limits (3,); with finite differences of v, a."""
        v_lim, a_lim, j_lim = limits
        ratios = np.array([np.max(np.abs(v) / v_lim), np.max(np.abs(a) / a_lim),
                           np.max(np.abs(j) / j_lim)])
        if finite_differences and len(v) > 1:
            ratios[1] = max(ratios[1], np.max(np.abs(np.diff(v, axis=0)) / (a_lim * self.dt)))
            ratios[2] = max(ratios[2], np.max(np.abs(np.diff(a, axis=0)) / (j_lim * self.dt)))
        return ratios

    def _plan_cartesian(self, k: int, kind: SegmentType, path: CartesianPath, q0: np.ndarray,
                        speed: float, acceleration_scaling: float, limits: tuple,
                        blend: float) -> _Piece:
        if path.length <= LENGTH_TOLERANCE:
            zero = np.zeros((1, 6))
            return _Piece(k, kind, q0[None, :].copy(), zero, zero.copy(), zero.copy(), 0.0,
                          limits, blend, path, path.positions(np.zeros(1)), speed, False)
        grid = self._grid(k, kind, path, q0)
        v_lim = limits[0]
        s_dot_max = float(np.min(v_lim / np.maximum(np.abs(grid.dq), 1e-12)))
        cartesian = (speed, self.cartesian_acceleration * acceleration_scaling,
                     self.cartesian_jerk * acceleration_scaling)
        bounds = np.array([min(cartesian[0], TIMING_MARGIN * s_dot_max), cartesian[1],
                           cartesian[2]])
        target = tuple(TIMING_MARGIN * x for x in limits)
        try:
            for iteration in range(SLOWDOWN_ITERATIONS):
                traj, (s, sd, sdd, sddd) = self._path_profile(path.length, tuple(bounds))
                dq = _interp_rows(grid.s, grid.dq, s)
                ddq = _interp_rows(grid.s, grid.ddq, s)
                dddq = _interp_rows(grid.s, grid.dddq, s)
                ratios = self._ratios(*self._joint_motion(dq, ddq, dddq, sd, sdd, sddd),
                                      target, False)
                mode = iteration
                if np.all(ratios <= 1.0):
                    q, v, a, j = self._exact_samples(k, kind, path, grid, s, sd, sdd, sddd)
                    q[0] = q0
                    ratios = self._ratios(v, a, j, limits, True)
                    if np.all(ratios <= 1.0):
                        break
                    ratios, mode = ratios / TIMING_MARGIN, SLOWDOWN_ITERATIONS
                bounds = self._slow_down(bounds, ratios, mode)
            else:
                raise self._fail_at("INVALID_GOAL", k, kind, path, float(s[np.argmax(sd)]),
                                    "the joint limits cannot be met")
        except ProfileError as exc:
            raise MotionPlanningError("INVALID_GOAL", f"segment {k} ({kind.name}): {exc}",
                                      k) from None
        slowed = bool(np.any(bounds < np.array(cartesian) * (1.0 - 1e-12)))
        _end_at_rest(v, a, j)
        return _Piece(k, kind, q, v, a, j, traj.duration, limits, blend, path,
                      path.positions(s), float(bounds[0]), slowed)

    @staticmethod
    def _slow_down(bounds: np.ndarray, ratios: np.ndarray, iteration: int) -> np.ndarray:
        """New (v, a, j) path limits: per-limit scaling first, uniform time scaling later.

        Uniform time scaling by c (v / c, a / c^2, j / c^3) scales every joint v, a, j by
        1/c, 1/c^2, 1/c^3, so ``c = max(r_v, sqrt(r_a), cbrt(r_j))`` always suffices.
        """
        ratios = np.where(ratios > 1.0, ratios * (1.0 + SLOWDOWN_STEP), 1.0)
        if iteration < SLOWDOWN_ITERATIONS // 3:
            return bounds / ratios
        c = max(ratios[0], math.sqrt(ratios[1]), ratios[2] ** (1.0 / 3.0))
        return bounds / np.array([c, c * c, c ** 3])

    def _exact_samples(self, k: int, kind: SegmentType, path: CartesianPath, grid: _Grid,
                       s: np.ndarray, sd: np.ndarray, sdd: np.ndarray,
                       sddd: np.ndarray) -> tuple[np.ndarray, ...]:
        """IK at every sample (on the grid's branch) and the joint v, a, j there."""
        q_ref = _interp_rows(grid.s, grid.q, s)
        q, _, reachable, _, _ = self._ik_chain(path, s, q_ref, grid.branch)
        jump = np.max(np.abs(q - q_ref), axis=1)
        problems = [(len(s), "", "")]
        if not np.all(reachable):
            problems.append((int(np.argmin(reachable)), "NO_IK_SOLUTION",
                             "the path leaves the workspace"))
        far = np.flatnonzero(jump > MAX_JOINT_PATH_RATE * GRID_STEP)
        if far.size:
            problems.append((int(far[0]), "INVALID_GOAL",
                             "the IK jumps between grid points (a singularity is crossed)"))
        limit, text = self._limit_violation(q)
        problems.append((limit, "JOINT_LIMITS_VIOLATED", text))
        i, code, text = min(problems, key=lambda p: p[0])
        if i < len(s):
            raise self._fail_at(code, k, kind, path, float(s[i]), text)
        q = np.clip(q, self.q_min, self.q_max)
        dq = self._joint_rates(q, path, s)
        ddq = _interp_rows(grid.s, grid.ddq, s)
        dddq = _interp_rows(grid.s, grid.dddq, s)
        v, a, j = self._joint_motion(dq, ddq, dddq, sd, sdd, sddd)
        return q, v, a, j

    # -- blending ----------------------------------------------------------------------

    def _tcp(self, piece: _Piece) -> np.ndarray:
        if piece.p_BT is None:
            piece.p_BT = self.kinematics.forward_kinematics_batch(piece.q)[:, :3, 3]
        return piece.p_BT

    def _tcp_length(self, piece: _Piece) -> float:
        if piece.path is not None:
            return piece.path.position_length
        p = self._tcp(piece)
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    def _blends(self, pieces: list[_Piece]) -> list[_Blend | None]:
        blends: list[_Blend | None] = []
        first_free = 0
        for k in range(len(pieces)):
            blend = None
            if k + 1 < len(pieces) and pieces[k].blend_requested > 0.0:
                blend = self._blend(pieces[k], pieces[k + 1], first_free)
            blends.append(blend)
            first_free = blend.i_out if blend is not None else 0
        return blends

    def _blend(self, before: _Piece, after: _Piece, first_free: int) -> _Blend | None:
        """Joint-space ruckig blend around the corner between two pieces, or None (fine)."""
        if len(before.q) < 3 or len(after.q) < 3:
            return None
        p_in, p_out = self._tcp(before), self._tcp(after)
        corner = p_in[-1]
        radius = min(before.blend_requested, 0.5 * self._tcp_length(before),
                     0.5 * self._tcp_length(after))
        limits = tuple(np.maximum(x, y) for x, y in zip(before.limits, after.limits))
        d_in = np.linalg.norm(p_in - corner, axis=1)
        d_out = np.linalg.norm(p_out - corner, axis=1)
        for _ in range(BLEND_ATTEMPTS):
            if radius <= LENGTH_TOLERANCE:
                return None
            outside_in = np.flatnonzero(d_in > radius)
            outside_out = np.flatnonzero(d_out > radius)
            if outside_in.size == 0 or outside_out.size == 0:
                radius *= 0.5
                continue
            i_in = int(outside_in[-1]) + 1
            i_out = int(outside_out[0]) - 1
            if i_in <= first_free or i_in >= len(before.q) - 1 or i_out <= 0:
                radius *= 0.5
                continue
            blend = self._blend_profile(before, after, i_in, i_out, limits)
            if blend is not None and self._blend_ok(blend, corner, radius):
                blend.radius = radius
                return blend
            radius *= 0.5
        return None

    def _blend_profile(self, before: _Piece, after: _Piece, i_in: int, i_out: int,
                       limits: tuple) -> _Blend | None:
        inp = make_input(before.q[i_in], before.v[i_in], before.a[i_in], after.q[i_out],
                         after.v[i_out], after.a[i_out], *limits, discrete=True)
        try:
            traj = calculate(inp, self.dt)
            m = int(round(traj.duration / self.dt))
            q, v, a, j = sample(traj, self.dt * np.arange(m + 1))
        except ProfileError:
            return None
        if m < 1:
            return None
        q[0], v[0], a[0] = before.q[i_in], before.v[i_in], before.a[i_in]
        q[-1], v[-1], a[-1] = after.q[i_out], after.v[i_out], after.a[i_out]
        return _Blend(0.0, i_in, i_out, q, v, a, j)

    def _blend_ok(self, blend: _Blend, corner: np.ndarray, radius: float) -> bool:
        """Within the joint limits and every TCP sample within ``radius`` of the corner.

        The corner lies on both programmed paths, so the blend then also stays within
        ``radius`` of them.
        """
        if np.any(blend.q < self.q_min - LIMIT_TOLERANCE) or np.any(
                blend.q > self.q_max + LIMIT_TOLERANCE):
            return False
        p = self.kinematics.forward_kinematics_batch(blend.q)[:, :3, 3]
        return bool(np.all(np.linalg.norm(p - corner, axis=1) <= radius + BLEND_TOLERANCE))

    # -- assembly ----------------------------------------------------------------------

    def _assemble(self, pieces: list[_Piece], blends: list[_Blend | None]) -> MotionPlan:
        parts: list[tuple[np.ndarray, ...]] = []
        seg_parts, blend_parts, infos = [], [], []
        count = 0
        for k, piece in enumerate(pieces):
            blend = blends[k]
            if k == 0:
                lo, t_start = 0, 0.0
            elif blends[k - 1] is None:
                lo, t_start = 1, (count - 1) * self.dt
            else:
                lo, t_start = blends[k - 1].i_out, count * self.dt
            stop = blend.i_in if blend is not None else len(piece.q) - 1
            rows = slice(lo, stop + 1)
            n = max(stop + 1 - lo, 0)
            parts.append((piece.q[rows], piece.v[rows], piece.a[rows], piece.j[rows]))
            seg_parts.append(np.full(n, k))
            blend_parts.append(np.zeros(n, dtype=bool))
            count += n
            t_end = (count - 1) * self.dt
            if blend is not None:
                inner = slice(1, len(blend.q) - 1)
                m = len(blend.q) - 2
                parts.append((blend.q[inner], blend.v[inner], blend.a[inner], blend.j[inner]))
                seg_parts.append(np.full(m, k))
                blend_parts.append(np.ones(m, dtype=bool))
                count += m
            infos.append(PlannedSegment(
                index=piece.index, type=piece.type, t_start=t_start, t_end=t_end,
                duration=piece.duration, q_start=piece.q[0].copy(), q_end=piece.q[-1].copy(),
                blend_requested=piece.blend_requested,
                blend_radius=blend.radius if blend is not None else 0.0,
                path_length=piece.path.length if piece.path is not None else 0.0,
                path_speed=piece.path_speed, slowed=piece.slowed))
        q, v, a, j = (np.concatenate([p[i] for p in parts]) for i in range(4))
        segment_index = np.concatenate(seg_parts)
        blend_mask = np.concatenate(blend_parts)
        paths = tuple(p.path for p in pieces)
        deviation = deviation_from_paths(self.kinematics, paths, segment_index, blend_mask, q)
        finite = np.isfinite(deviation)
        t = self.dt * np.arange(len(q))
        for x in (t, q, v, a, j, segment_index, blend_mask):
            x.setflags(write=False)
        return MotionPlan(t=t, q=q, v=v, a=a, j=j, segment_index=segment_index,
                          blend=blend_mask, segments=tuple(infos), duration=float(t[-1]),
                          max_path_deviation=float(np.max(deviation[finite])) if np.any(finite)
                          else math.nan,
                          dt=self.dt, paths=paths, kinematics=self.kinematics)
