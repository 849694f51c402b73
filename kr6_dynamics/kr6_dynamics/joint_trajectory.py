"""The joint_trajectory_controller of the simulated robot (pure core, no rclpy).

What ros2_controllers' ``joint_trajectory_controller`` (jazzy) does, run once per physics
step inside ``sim_robot`` (one interpolator, in the loop that applies it):

* :func:`validate_trajectory` -- ``validate_trajectory_msg``: joints by name in any
  order (all six), points with strictly increasing ``time_from_start``, position arrays
  of six (velocities / accelerations empty or six), no effort, a trajectory with a
  start stamp that ends in the past is old. kr6 adds: finite numbers only and every
  point within the joint limits (refused before anything moves).
* :class:`TrajectorySampler` -- ``Trajectory::sample``: before the first point it
  interpolates from the state the trajectory started from; between two points linear
  (positions only), cubic (both carry velocities) or quintic (velocities and
  accelerations), per segment by what the two points carry; after the last point the
  last point.
* :class:`TrajectoryController` -- the update loop: tolerances
  (``tolerances.hpp``: path tolerances while moving, goal tolerances after the last
  point, ``goal_time`` tolerance), preemption (a new trajectory replaces the running
  one from the current reference), cancel, and holding; :meth:`TrajectoryController.query`
  -- ``query_state_service``: the reference of the running trajectory at a given time.

kr6 departures, each because the simulated drives allow better: a cancel, a tolerance
violation and a trajectory that ends in motion all bring the robot to rest jerk-limited
(ruckig, within the acceleration and jerk limits, :func:`stop_trajectory`) instead of
freezing the position reference; the sampled reference is clamped to the joint limits
(counted in :attr:`TrajectoryController.clamped_steps`; trajectories that ended in
motion in :attr:`TrajectoryController.ran_out`).

Times are seconds on the simulated robot's clock; joint vectors (6,) in joint_a1..a6
order (rad, rad/s, rad/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import numpy as np

from kr6_dynamics._physics_kernel import evaluate
from kr6_dynamics.servo import N_JOINTS, Reference
from kr6_kinematics.motion_profile import (ProfileError, calculate, make_stop_input,
                                           sample_phases)

if TYPE_CHECKING:
    from kr6_dynamics.physics import PhysicsStepper

#: FollowJointTrajectory result codes (control_msgs/action/FollowJointTrajectory).
SUCCESSFUL = "SUCCESSFUL"
INVALID_GOAL = "INVALID_GOAL"
INVALID_JOINTS = "INVALID_JOINTS"
OLD_HEADER_TIMESTAMP = "OLD_HEADER_TIMESTAMP"
PATH_TOLERANCE_VIOLATED = "PATH_TOLERANCE_VIOLATED"
GOAL_TOLERANCE_VIOLATED = "GOAL_TOLERANCE_VIOLATED"
#: A tolerance of -1 in a goal erases the default (tolerances.hpp ``ERASE_VALUE``).
ERASE_TOLERANCE = -1.0
#: Velocities at the end of a trajectory below this count as zero (float epsilon, as
#: ``validate_trajectory_msg``).
ZERO_VELOCITY = float(np.finfo(np.float32).eps)
#: Stops (cancel, tolerance violation, end in motion) are sampled at this interval (s)
#: and at every phase switch, so the quintic interpolation reproduces the jerk-limited
#: profile exactly.
STOP_SAMPLE_DT = 0.004


class TrajectoryRejected(ValueError):
    """A trajectory refused before anything moves; ``code`` one of the result codes."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class TrajectoryPoints:
    """A validated trajectory in the controller's joint order.

    ``start`` (s, simulated clock) is the time of ``time_from_start = 0``, or None to
    start at the first sample ("now"); ``t`` (N,) time from start (s); ``q, v, a``
    (N, 6), ``v``/``a`` zero where a point carries none (``has_v``/``has_a`` (N,)).
    """

    start: float | None
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    has_v: np.ndarray
    has_a: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])


@dataclass(frozen=True)
class Tolerances:
    """Per-joint tolerances (6,) each, 0 = not checked (``StateTolerances``)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))

    def violation(self, error_q: np.ndarray, error_v: np.ndarray,
                  joint_names: Sequence[str]) -> str | None:
        """None if the errors are within the tolerances, else what is violated.

        No acceleration is measured (as a ros2_control hardware without an acceleration
        state interface), so acceleration tolerances are never violated.
        """
        for kind, tol, err in (("position", self.position, error_q),
                               ("velocity", self.velocity, error_v)):
            bad = (tol > 0.0) & (np.abs(err) > tol)
            if bad.any():
                i = int(np.argmax(bad))
                return (f"{joint_names[i]} {kind} error {err[i]:.6g} exceeds the tolerance "
                        f"{tol[i]:.6g}")
        return None


@dataclass(frozen=True)
class SegmentTolerances:
    """``path`` while moving, ``goal`` after the last point, ``goal_time`` (s, 0 = wait)."""

    path: Tolerances = field(default_factory=Tolerances)
    goal: Tolerances = field(default_factory=Tolerances)
    goal_time: float = 0.0


def _resolve(default: float, requested: float, what: str) -> float:
    """``resolve_tolerance_source``: > 0 replaces, -1 erases, 0 keeps the default."""
    if not math.isfinite(requested):
        raise TrajectoryRejected(INVALID_GOAL, f"{what}: not finite ({requested})")
    if requested > 0.0:
        return requested
    if abs(requested - ERASE_TOLERANCE) < ZERO_VELOCITY:
        return 0.0
    if requested < 0.0:
        raise TrajectoryRejected(INVALID_GOAL, f"{what}: illegal tolerance {requested} "
                                 f"(> 0, 0 for the default or -1 for none)")
    return default


def goal_tolerances(default: SegmentTolerances, joint_names: Sequence[str],
                    path: Sequence[tuple[str, float, float, float]],
                    goal: Sequence[tuple[str, float, float, float]],
                    goal_time: float) -> SegmentTolerances:
    """The tolerances of one action goal over the controller's defaults.

    ``path``/``goal``: (joint name, position, velocity, acceleration) per entry of the
    goal's ``path_tolerance``/``goal_tolerance``. ros2_controllers logs a bad entry and
    falls back to the defaults; kr6 refuses the goal (INVALID_GOAL, or INVALID_JOINTS for
    an unknown joint) so that a tolerance is never silently ignored.
    """
    out = []
    for which, defaults, entries in (("path_tolerance", default.path, path),
                                     ("goal_tolerance", default.goal, goal)):
        arrays = [defaults.position.copy(), defaults.velocity.copy(),
                  defaults.acceleration.copy()]
        for name, *values in entries:
            if name not in joint_names:
                raise TrajectoryRejected(INVALID_JOINTS, f"{which}: unknown joint '{name}' "
                                         f"(joints: {', '.join(joint_names)})")
            i = list(joint_names).index(name)
            for array, value, kind in zip(arrays, values,
                                          ("position", "velocity", "acceleration")):
                array[i] = _resolve(array[i], float(value), f"{which}[{name}].{kind}")
        out.append(Tolerances(*arrays))
    return SegmentTolerances(out[0], out[1], _resolve(default.goal_time, goal_time,
                                                      "goal_time_tolerance"))


def _first_bad_row(values: np.ndarray, counts: np.ndarray, what: str, required: bool,
                   n_joints: int) -> tuple[int, str] | None:
    """(point index, problem) of the first point whose ``what`` array is not empty (when
    not ``required``) or ``n_joints`` finite values; None if every point's is."""
    wrong = counts != n_joints
    if not required:
        wrong &= counts != 0
    bad = wrong.copy()
    if values.shape[1] == n_joints:
        bad |= (counts == n_joints) & ~np.isfinite(values).all(axis=1)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    if counts[k] == 0:
        return k, f"points[{k}].{what}: empty"
    if wrong[k]:
        return k, f"points[{k}].{what}: {counts[k]} values for {n_joints} joints"
    return k, f"points[{k}].{what}: not finite ({values[k].tolist()})"


def validate_trajectory(joint_names: Sequence[str], start: float | None, times: np.ndarray,
                        positions: tuple[np.ndarray, np.ndarray],
                        velocities: tuple[np.ndarray, np.ndarray],
                        accelerations: tuple[np.ndarray, np.ndarray],
                        efforts: tuple[np.ndarray, np.ndarray], *,
                        controller_joints: Sequence[str], q_min: np.ndarray,
                        q_max: np.ndarray, now: float,
                        allow_nonzero_velocity_at_end: bool) -> TrajectoryPoints:
    """A trajectory message's content as :class:`TrajectoryPoints`, or TrajectoryRejected.

    ``start`` (s, simulated clock) from the header stamp, None for a zero stamp;
    ``times`` (N,) each point's ``time_from_start`` (s); each array field of the points
    as (values (N, width), counts (N,)) (``conversions.point_arrays``; joints in the
    order of ``joint_names``). ``now`` (s) the controller's clock. Checked for all
    points at once; the first offending point is named.
    """
    names = list(joint_names)
    if not names:
        raise TrajectoryRejected(INVALID_JOINTS, "empty joint_names")
    if len(set(names)) != len(names):
        raise TrajectoryRejected(INVALID_JOINTS, f"joint_names repeat a joint: {names}")
    unknown = [n for n in names if n not in controller_joints]
    if unknown:
        raise TrajectoryRejected(INVALID_JOINTS, f"unknown joints {unknown} (the controller's "
                                 f"joints: {', '.join(controller_joints)})")
    if len(names) != len(controller_joints):
        missing = [n for n in controller_joints if n not in names]
        raise TrajectoryRejected(INVALID_JOINTS, f"joints {missing} missing: every joint of "
                                 f"the controller must be in the trajectory")
    t = np.array(times, dtype=float).reshape(-1)
    n = len(t)
    if n == 0:
        raise TrajectoryRejected(INVALID_GOAL, "empty trajectory: no points")
    order = [names.index(j) for j in controller_joints]
    if not np.isfinite(t).all() or t[0] < 0.0:
        raise TrajectoryRejected(INVALID_GOAL, f"points[0].time_from_start: {t[0]} is negative")
    steps = np.diff(t)
    if (steps <= 0.0).any():
        k = int(np.argmax(steps <= 0.0))
        raise TrajectoryRejected(INVALID_GOAL, f"time between points {k} and {k + 1} is not "
                                 f"strictly increasing ({t[k]:.9f} s, {t[k + 1]:.9f} s)")
    # The first offending point; within a point: effort, positions, velocities,
    # accelerations (the order validate_trajectory_msg checks them in).
    problems = []
    effort_counts = np.asarray(efforts[1])
    if (effort_counts > 0).any():
        k = int(np.argmax(effort_counts > 0))
        problems.append((k, f"points[{k}].effort: trajectories with effort are not "
                            f"supported (position-controlled joints)"))
    fields = (("positions", positions, True), ("velocities", velocities, False),
              ("accelerations", accelerations, False))
    arrays = []
    for what, (values, counts), required in fields:
        values, counts = np.asarray(values, dtype=float), np.asarray(counts)
        bad = _first_bad_row(values, counts, what, required, len(order))
        if bad is not None:
            problems.append(bad)
        arrays.append((values, counts))
    if problems:
        raise TrajectoryRejected(INVALID_GOAL, min(problems, key=lambda p: p[0])[1])
    # Rows without values are zero (PointArrays), so v and a are zero where none is given.
    (q, _), (v, has_v), (a, has_a) = (
        (values[:, order] if values.shape[1] else np.zeros((n, N_JOINTS)), counts > 0)
        for values, counts in arrays)
    low, high = q < q_min, q > q_max
    if low.any() or high.any():
        k, i = np.argwhere(low | high)[0]
        raise TrajectoryRejected(INVALID_GOAL, f"points[{k}]: {controller_joints[i]} at "
                                 f"{q[k, i]:.6f} rad is outside its limits "
                                 f"[{q_min[i]:.6f}, {q_max[i]:.6f}] rad")
    if not allow_nonzero_velocity_at_end and has_v[-1]:
        moving = np.abs(v[-1]) > ZERO_VELOCITY
        if moving.any():
            i = int(np.argmax(moving))
            raise TrajectoryRejected(INVALID_GOAL, f"velocity of the last point of "
                                     f"{controller_joints[i]} is not zero: {v[-1, i]:.15f}")
    if start is not None and start + t[-1] < now:
        raise TrajectoryRejected(OLD_HEADER_TIMESTAMP, f"trajectory with start time "
                                 f"{start:.6f} s ends in the past ({start + t[-1]:.6f} s < "
                                 f"now {now:.6f} s)")
    for array in (q, v, a, t, has_v, has_a):
        array.flags.writeable = False
    return TrajectoryPoints(start, t, q, v, a, has_v, has_a)


# Coefficient of s^p of q, v and a for a polynomial with coefficients c_0..c_5:
# q: c_p, v: (p + 1) c_(p+1), a: (p + 1)(p + 2) c_(p+2). _DERIVE[m] maps c (6,) to the
# six power coefficients of output m.
_DERIVE = np.zeros((3, 6, 6))
for _p in range(6):
    _DERIVE[0, _p, _p] = 1.0
    if _p + 1 < 6:
        _DERIVE[1, _p, _p + 1] = _p + 1
    if _p + 2 < 6:
        _DERIVE[2, _p, _p + 2] = (_p + 1) * (_p + 2)


def segment_coefficients(T: float, q0: np.ndarray, v0: np.ndarray | None,
                         a0: np.ndarray | None, q1: np.ndarray, v1: np.ndarray | None,
                         a1: np.ndarray | None) -> np.ndarray:
    """Polynomial coefficients (6 powers, 6 joints) of one segment of duration T (s).

    ``Trajectory::interpolate_between_points``: linear without velocities, cubic with
    velocities at both ends, quintic with velocities and accelerations at both ends.
    """
    c = np.zeros((6, N_JOINTS))
    c[0] = q0
    if v0 is None or v1 is None:
        c[1] = (q1 - q0) / T
        return c
    c[1] = v0
    if a0 is None or a1 is None:
        c[2] = (-3.0 * q0 + 3.0 * q1 - 2.0 * v0 * T - v1 * T) / T ** 2
        c[3] = (2.0 * q0 - 2.0 * q1 + v0 * T + v1 * T) / T ** 3
        return c
    T2 = T * T
    c[2] = 0.5 * a0
    c[3] = (-20.0 * q0 + 20.0 * q1 - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * T
            - 8.0 * v1 * T) / (2.0 * T ** 3)
    c[4] = (30.0 * q0 - 30.0 * q1 + 3.0 * a0 * T2 - 2.0 * a1 * T2 + 16.0 * v0 * T
            + 14.0 * v1 * T) / (2.0 * T ** 4)
    c[5] = (-12.0 * q0 + 12.0 * q1 - a0 * T2 + a1 * T2 - 6.0 * v0 * T
            - 6.0 * v1 * T) / (2.0 * T ** 5)
    return c


#: Segments whose matrices :class:`TrajectorySampler` computes at once.
SEGMENT_CHUNK = 32


def segment_matrices(points: TrajectoryPoints, start: float, first: int, last: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(start times (K,) s, (K, 6, 24) power-basis matrices) of segments ``first`` ..
    ``last - 1`` (``first`` >= 1; segment k runs from point k - 1 to point k).

    :func:`segment_coefficients` and :meth:`TrajectorySampler._enter` for many segments
    at once: the same operations on each element, so the same numbers.
    """
    n = N_JOINTS
    prev, cur = slice(first - 1, last - 1), slice(first, last)
    t0 = start + points.t[prev]
    T = (start + points.t[cur]) - t0
    K = len(T)
    q0, q1 = points.q[prev], points.q[cur]
    v0, v1, a0, a1 = points.v[prev], points.v[cur], points.a[prev], points.a[cur]
    has_v = points.has_v[prev] & points.has_v[cur]
    has_a = has_v & points.has_a[prev] & points.has_a[cur]
    still = T <= 0.0                    # zero-length segments: q1 only (below)
    Tc = np.where(still, 1.0, T)[:, None]
    T2 = Tc * Tc
    c = np.zeros((K, 6, n))
    c[:, 0] = q0
    linear = ~has_v
    c[linear, 1] = ((q1 - q0) / Tc)[linear]
    cubic = has_v & ~has_a
    c[has_v, 1] = v0[has_v]
    c[cubic, 2] = ((-3.0 * q0 + 3.0 * q1 - 2.0 * v0 * Tc - v1 * Tc) / Tc ** 2)[cubic]
    c[cubic, 3] = ((2.0 * q0 - 2.0 * q1 + v0 * Tc + v1 * Tc) / Tc ** 3)[cubic]
    c[has_a, 2] = (0.5 * a0)[has_a]
    c[has_a, 3] = ((-20.0 * q0 + 20.0 * q1 - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * Tc
                    - 8.0 * v1 * Tc) / (2.0 * Tc ** 3))[has_a]
    c[has_a, 4] = ((30.0 * q0 - 30.0 * q1 + 3.0 * a0 * T2 - 2.0 * a1 * T2 + 16.0 * v0 * Tc
                    + 14.0 * v1 * Tc) / (2.0 * Tc ** 4))[has_a]
    c[has_a, 5] = ((-12.0 * q0 + 12.0 * q1 - a0 * T2 + a1 * T2 - 6.0 * v0 * Tc
                    - 6.0 * v1 * Tc) / (2.0 * Tc ** 5))[has_a]
    matrices = np.zeros((K, 6, 4 * n))
    for m in range(3):
        matrices[:, :, m * n:(m + 1) * n] = _DERIVE[m] @ c
    if still.any():
        matrices[still] = 0.0
        matrices[still, 0, :n] = q1[still]
    return t0, matrices


class TrajectorySampler:
    """Samples one :class:`TrajectoryPoints` (``Trajectory::sample``) into a Reference.

    ``t_before`` (s) and ``q, v, a`` the state the trajectory starts from (the segment
    before its first point). The segment in use is converted once into a (6, 24)
    power-basis matrix, so a sample costs one evaluation of it (Horner's rule, in C:
    :func:`kr6_dynamics._physics_kernel.evaluate`, which the C steps of
    :meth:`native_steps` use too) written into the Reference's packed
    ``[q; v; a; tau_ff]``. Between points the matrices of
    :data:`SEGMENT_CHUNK` segments are computed at once when the first of them is entered
    (:func:`segment_matrices`; the same numbers as one at a time, tested): a streamed
    window has a point every few ms, and one segment at a time cost sim_robot a quarter
    of its per-step sampling (``bench/bench_motion.py``, the milling program's CPU).
    """

    def __init__(self, points: TrajectoryPoints, t_before: float, q: np.ndarray,
                 v: np.ndarray, a: np.ndarray) -> None:
        self.points = points
        self.start = t_before if points.start is None else points.start
        self.t_before = t_before
        self._before = (np.array(q, dtype=float), np.array(v, dtype=float),
                        np.array(a, dtype=float))
        self._packed = np.zeros(4 * N_JOINTS)
        self.reference = Reference(self._packed)
        self._matrix = np.zeros((6, 4 * N_JOINTS))
        self._segment = -2
        self._seg_t0 = 0.0
        self.index = 0
        self._chunk_first = 0
        self._chunk_t0 = np.zeros(0)
        self._chunk = np.zeros((0, 6, 4 * N_JOINTS))

    @property
    def end(self) -> float:
        """Time (s, simulated clock) of the last point."""
        return self.start + self.points.duration

    def _enter(self, k: int) -> None:
        """Segment k ends at point k (k = 0: from the state before the trajectory)."""
        if k > 0:
            j = k - self._chunk_first
            if not 0 <= j < len(self._chunk_t0):
                last = min(k + SEGMENT_CHUNK, len(self.points.t))
                self._chunk_t0, self._chunk = segment_matrices(self.points, self.start, k,
                                                               last)
                self._chunk_first, j = k, 0
            self._matrix = self._chunk[j]
            self._seg_t0 = float(self._chunk_t0[j])
        else:
            self._seg_t0, self._matrix = self.segment_matrix(0)
        self._segment = k

    def segment_matrix(self, k: int) -> tuple[float, np.ndarray]:
        """(start time (s), (6, 24) power-basis matrix) of segment k alone: what the
        sampler uses for segment 0 (from the state before the trajectory), and the
        one-segment formulation :func:`segment_matrices` is tested against."""
        p = self.points
        if k == 0:
            q0, v0, a0 = self._before
            t0 = self.t_before
            v0 = v0 if p.has_v[0] else None
            a0 = a0 if p.has_a[0] else None
        else:
            t0 = self.start + p.t[k - 1]
            q0 = p.q[k - 1]
            v0 = p.v[k - 1] if p.has_v[k - 1] else None
            a0 = p.a[k - 1] if p.has_a[k - 1] else None
        t1 = self.start + p.t[k]
        T = t1 - t0
        v1 = p.v[k] if p.has_v[k] else None
        a1 = p.a[k] if p.has_a[k] else None
        n = N_JOINTS
        matrix = np.zeros((6, 4 * n))
        if T <= 0.0:
            matrix[0, :n] = p.q[k]
        else:
            c = segment_coefficients(T, q0, v0, a0, p.q[k], v1, a1)
            for m in range(3):
                matrix[:, m * n:(m + 1) * n] = _DERIVE[m] @ c
        return float(t0), matrix

    def state_at(self, t: float) -> tuple[int, np.ndarray | None]:
        """(where, [q; v; a; tau_ff] (24,)) of the reference at time t (s), leaving the
        sampler as it is: ``where`` -1 before :attr:`t_before` (when the trajectory took
        over; None: nothing to sample), 0 within it, 1 at or past the last point (the last
        point). The same numbers as :meth:`sample` at t (tested bit for bit).
        """
        if t < self.t_before:
            return -1, None
        p = self.points
        packed = np.zeros(4 * N_JOINTS)
        if t - self.start >= p.t[-1]:
            self._pack_last(packed)
            return 1, packed
        k = int(np.searchsorted(p.t, t - self.start, side="right"))
        seg_t0, matrix = self.segment_matrix(k)
        self._evaluate(t, k, seg_t0, matrix, packed)
        return 0, packed

    def _pack_last(self, packed: np.ndarray) -> None:
        """[q; v; a; 0] of the last point into ``packed``."""
        p, n = self.points, N_JOINTS
        packed[:] = 0.0
        packed[:n] = p.q[-1]
        packed[n:2 * n] = p.v[-1]
        packed[2 * n:3 * n] = p.a[-1]

    def _evaluate(self, t: float, k: int, seg_t0: float, matrix: np.ndarray,
                  packed: np.ndarray) -> None:
        """[q; v; a; tau_ff] at time t on segment k (starting at ``seg_t0``, power-basis
        ``matrix``) into ``packed``."""
        evaluate(min(max(t - seg_t0, 0.0), self.start + self.points.t[k] - seg_t0), matrix,
                 packed)

    def sample(self, t: float) -> bool:
        """Write the reference at time t into :attr:`reference`; True once past the end.

        :attr:`index` is the point the sample moves towards (N past the end).
        """
        p = self.points
        n_points = len(p.t)
        local = t - self.start
        if local >= p.t[-1]:
            self.index = n_points
            if self._segment != n_points:
                self._pack_last(self._packed)
                self._segment = n_points
            return True
        k = self.index
        if k >= n_points or local < (p.t[k - 1] if k > 0 else -math.inf):
            k = 0
        while local >= p.t[k]:
            k += 1
        self.index = k
        if k != self._segment:
            self._enter(k)
        self._evaluate(t, k, self._seg_t0, self._matrix, self._packed)
        return False

    def native_steps(self, physics: PhysicsStepper, count: int, limits: np.ndarray,
                     tol: np.ndarray | None, t_stop: float, gains: np.ndarray
                     ) -> tuple[int, int]:
        """Up to ``count`` steps of ``physics`` (servo toward :meth:`sample`, clamped to
        ``limits`` [q_min; q_max] (12,) rad), run by the kernel without Python between
        them; it stops before a step that reaches ``t_stop`` (s), the end of the
        trajectory, a segment past the chunk of matrices, a violation of the path
        tolerances ``tol`` [position; velocity] (12,) (None: not checked) or a
        divergence, which the caller runs the Python way. Returns (steps run, references
        clamped); the sampler is left as :meth:`sample` leaves it.
        """
        k = self.index
        if self._segment != k or k >= len(self.points.t):
            return 0, 0
        done, k_new, clamped = physics.track_steps(
            count, self.start, self.points.t, k, self._seg_t0, self._matrix,
            self._chunk_first, self._chunk_t0, self._chunk, self._packed, limits,
            tol, t_stop, gains)
        if k_new != k:
            j = k_new - self._chunk_first
            self._matrix = self._chunk[j]
            self._seg_t0 = float(self._chunk_t0[j])
            self.index = self._segment = k_new
        return done, clamped


def stop_trajectory(q: np.ndarray, v: np.ndarray, a: np.ndarray, a_max: np.ndarray,
                    j_max: np.ndarray) -> TrajectoryPoints:
    """Jerk-limited stop from (q, v, a) to rest (ruckig), as points from time 0 (s).

    Sampled every :data:`STOP_SAMPLE_DT` and at the profile's phase switches, with
    positions, velocities and accelerations (quintic interpolation: exact).
    """
    a_lim = np.maximum(a_max, np.abs(a))
    try:
        t, qs, vs, accs, _ = sample_phases(
            calculate(make_stop_input(q, v, a, a_lim, j_max)), STOP_SAMPLE_DT)
    except ProfileError:
        t, qs, vs, accs = np.zeros(1), q[None, :], np.zeros((1, 6)), np.zeros((1, 6))
    vs, accs = vs.copy(), accs.copy()
    vs[-1] = 0.0
    accs[-1] = 0.0
    ones = np.ones(len(t), dtype=bool)
    return TrajectoryPoints(None, np.asarray(t, dtype=float), np.asarray(qs, dtype=float),
                            vs, accs, ones, ones)


@dataclass(frozen=True)
class TrajectoryQuery:
    """What ``query_state`` answers: ``success`` only for a time within the running
    trajectory, else ``message`` says why; ``q, v`` (6,) rad, rad/s and ``a`` (6,) rad/s^2
    (None where nothing was sampled: a measured state has no acceleration)."""

    success: bool
    message: str
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray | None


@dataclass
class Goal:
    """An action goal the controller runs: ``outcome`` (code, message) once it ended."""

    tolerances: SegmentTolerances
    outcome: tuple[str, str] | None = None


class TrajectoryController:
    """The update loop of a joint_trajectory_controller, one :meth:`reference` per step.

    Holds at :attr:`hold_q` without a trajectory. :meth:`follow` replaces the running
    trajectory (its goal is returned, preempted), starting from the current reference
    (``interpolate_from_desired_state``) or, when none is running, from the measured
    state. Joint limits ``q_min, q_max`` (rad), stop limits ``a_max`` (rad/s^2),
    ``j_max`` (rad/s^3).
    """

    def __init__(self, joint_names: Sequence[str], q_min: np.ndarray, q_max: np.ndarray,
                 a_max: np.ndarray, j_max: np.ndarray, q_hold: np.ndarray,
                 tolerances: SegmentTolerances | None = None) -> None:
        self.joint_names = list(joint_names)
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        self.a_max, self.j_max = np.asarray(a_max, float), np.asarray(j_max, float)
        self.tolerances = tolerances or SegmentTolerances()
        self.sampler: TrajectorySampler | None = None
        self.goal: Goal | None = None
        self.clamped_steps = 0
        self.ran_out = 0
        self.t = 0.0
        self._hold = Reference.hold(np.clip(q_hold, self.q_min, self.q_max))
        self.reference = self._hold
        self._stopping = False
        self._error = np.zeros(2 * N_JOINTS)
        self._limits = np.concatenate([self.q_min, self.q_max])
        self._path_tol: tuple[Goal | None, np.ndarray | None] = (None, None)
        #: Trajectories waiting for their start, earliest first (each runs from its start
        #: until the next one's).
        self._queue: list[tuple[TrajectoryPoints, Goal | None]] = []

    @property
    def active(self) -> bool:
        """True while a trajectory (or a stop) is being followed or one is waiting."""
        return self.sampler is not None or bool(self._queue)

    @property
    def hold_q(self) -> np.ndarray:
        return self._hold.q

    def hold(self, q: np.ndarray) -> list[Goal]:
        """Stand still at q now (reset, set_state, torque mode); returns the goals ended."""
        self.sampler = None
        self._stopping = False
        self._hold = Reference.hold(np.clip(q, self.q_min, self.q_max))
        self.reference = self._hold
        return self._release(queued_from=-math.inf)

    def _release(self, queued_from: float = math.inf) -> list[Goal]:
        """The running goal, and the queued ones starting at or after ``queued_from``
        (their trajectories leave the queue), released."""
        goals = [self.goal] if self.goal is not None else []
        self.goal = None
        kept = []
        for points, goal in self._queue:
            if points.start >= queued_from:
                if goal is not None:
                    goals.append(goal)
            else:
                kept.append((points, goal))
        self._queue = kept
        return goals

    def follow(self, points: TrajectoryPoints, t: float, q: np.ndarray, v: np.ndarray,
               goal: Goal | None = None) -> list[Goal]:
        """Run ``points`` from time t (s); returns the goals it preempts.

        A trajectory whose start lies in the future waits for it: whatever runs (or is
        queued to start before it) goes on until then, ROS 1's trajectory replacement;
        the new one then starts from the reference at its start, and replaces whatever
        was queued to start later. ``q, v`` the measured state, the start when nothing
        is running.
        """
        self.t = t
        if points.start is not None and points.start > t:
            preempted = self._release(queued_from=points.start)
            self._queue.append((points, goal))
            return preempted
        preempted = self._release(queued_from=-math.inf)
        self._start(points, goal, q, v)
        return preempted

    def _start(self, points: TrajectoryPoints, goal: Goal | None, q: np.ndarray,
               v: np.ndarray) -> None:
        if self.sampler is not None:
            ref = self.reference
            start = (ref.q.copy(), ref.v.copy(), ref.a.copy())
        else:
            start = (np.array(q, float), np.array(v, float), np.zeros(N_JOINTS))
        self.sampler = TrajectorySampler(points, self.t, *start)
        self._stopping = False
        self.goal = goal

    def stop(self, from_measured: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Come to rest jerk-limited from the current reference (or a measured q, v)."""
        if from_measured is not None:
            q, v = from_measured
            a = np.zeros(N_JOINTS)
        elif self.sampler is not None:
            ref = self.reference
            q, v, a = ref.q.copy(), ref.v.copy(), ref.a.copy()
        else:
            return
        points = stop_trajectory(np.clip(q, self.q_min, self.q_max), v, a, self.a_max,
                                 self.j_max)
        self.sampler = TrajectorySampler(points, self.t, q, v, a)
        self._stopping = True

    def has_goal(self, goal: Goal) -> bool:
        """True if ``goal`` runs or waits for its start."""
        return self.goal is goal or any(g is goal for _, g in self._queue)

    def cancel(self) -> list[Goal]:
        """Cancel: the goals are released and the robot comes to rest jerk-limited."""
        goals = self._release(queued_from=-math.inf)
        self.stop()
        return goals

    def query(self, t: float, q: np.ndarray, v: np.ndarray) -> TrajectoryQuery:
        """``query_state_service`` of ros2_controllers: the reference the running
        trajectory commands at time t (s), clamped to the limits as :meth:`reference_at`
        clamps it, without changing anything. ``q, v`` the measured state (rad, rad/s).

        As upstream, ``success`` is False, with the reason in ``message``, for a time
        before the running trajectory took over (the measured state is returned), at or
        after its last point (the last point) and while holding (the hold point). kr6
        queues a trajectory with a future start; from that start on the state is not
        known before it begins (from the reference it finds then), so a time at or past
        it is refused too (the measured state).
        """
        measured = (np.array(q, dtype=float), np.array(v, dtype=float), None)
        if self._queue and t >= self._queue[0][0].start:
            return TrajectoryQuery(
                False, f"a trajectory queued to start at {self._queue[0][0].start:.6f} s "
                       f"runs by {t:.6f} s: its states are known once it starts", *measured)
        sampler = self.sampler
        if sampler is None:
            hold = self._hold
            return TrajectoryQuery(False, "no trajectory is running: holding position",
                                   hold.q.copy(), hold.v.copy(), hold.a.copy())
        where, packed = sampler.state_at(t)
        if packed is None:
            return TrajectoryQuery(
                False, f"{t:.6f} s is earlier than the start of the running trajectory "
                       f"({sampler.t_before:.6f} s)", *measured)
        n = N_JOINTS
        q_ref = np.clip(packed[:n], self.q_min, self.q_max)
        v_ref, a_ref = packed[n:2 * n], packed[2 * n:3 * n]
        if where > 0:
            return TrajectoryQuery(
                False, f"{t:.6f} s is at or past the end of the running trajectory "
                       f"({sampler.end:.6f} s): its last point", q_ref, v_ref, a_ref)
        return TrajectoryQuery(True, "", q_ref, v_ref, a_ref)

    def reference_at(self, t: float, state: np.ndarray) -> Reference:
        """The reference for the step at time t (s); ``state`` the measured [q; v] (12,)."""
        self.t = t
        if self._queue and t >= self._queue[0][0].start:
            due = 0
            while due + 1 < len(self._queue) and t >= self._queue[due + 1][0].start:
                due += 1
            points, goal = self._queue[due]
            del self._queue[:due + 1]
            self._start(points, goal, state[:N_JOINTS], state[N_JOINTS:])
        sampler = self.sampler
        if sampler is None:
            return self._hold
        finished = sampler.sample(t)
        ref = sampler.reference
        goal = self.goal
        if goal is not None and goal.outcome is None:
            self._check(goal, ref, state, finished, t - sampler.end)
            if self.sampler is not sampler:
                return self.reference_at(t, state)
        if finished and self.goal is None and self.sampler is sampler:
            if np.any(np.abs(ref.v) > ZERO_VELOCITY) and not self._stopping:
                self.ran_out += 1
                self.stop()
                return self.reference_at(t, state)
            self._hold = Reference.hold(ref.q)
            self.sampler = None
            self._stopping = False
            self.reference = self._hold
            return self._hold
        q_ref = sampler._packed[:N_JOINTS]
        if (q_ref < self.q_min).any() or (q_ref > self.q_max).any():
            np.clip(q_ref, self.q_min, self.q_max, out=q_ref)
            self.clamped_steps += 1
        self.reference = ref
        return ref

    def native_steps(self, physics: PhysicsStepper, count: int, gains: np.ndarray) -> int:
        """Up to ``count`` steps of :meth:`reference_at` followed by
        ``physics.servo_steps(1, ...)`` with ``gains``, run by the C kernel while no step
        needs a decision of this class (``physics`` native, a trajectory running, no start
        of a queued one, no end, no tolerance violated); returns the steps run (0 ..
        count). The caller runs the next step the Python way: the same numbers either
        way (``test_native_tracking.py``), the Python a quarter of sim_robot's CPU
        while it moved (``bench/bench_motion.py``).
        """
        sampler = self.sampler
        if sampler is None or not physics.native:
            return 0
        goal = self.goal
        tol = None
        if goal is not None and goal.outcome is None:
            if self._path_tol[0] is not goal:
                path = goal.tolerances.path
                self._path_tol = (goal, np.concatenate([path.position, path.velocity]))
            tol = self._path_tol[1]
        t_stop = self._queue[0][0].start if self._queue else math.inf
        done, clamped = sampler.native_steps(physics, count, self._limits, tol, t_stop, gains)
        if done:
            self.t = physics.step_time(-1)
            self.reference = sampler.reference
            self.clamped_steps += clamped
        return done

    def _check(self, goal: Goal, ref: Reference, state: np.ndarray, finished: bool,
               past_end: float) -> None:
        """Tolerances of the running goal (``update()`` of the controller)."""
        error = self._error
        np.subtract(ref.qv, state, out=error)
        e_q, e_v = error[:N_JOINTS], error[N_JOINTS:]
        tol = goal.tolerances
        if not finished:
            what = tol.path.violation(e_q, e_v, self.joint_names)
            if what is not None:
                goal.outcome = (PATH_TOLERANCE_VIOLATED,
                                f"Aborted due to path tolerance violation: {what}")
                self.goal = None
                self.stop(from_measured=(state[:N_JOINTS].copy(), state[N_JOINTS:].copy()))
            return
        what = tol.goal.violation(e_q, e_v, self.joint_names)
        if what is None:
            goal.outcome = (SUCCESSFUL, "Goal successfully reached!")
            self.goal = None
        elif tol.goal_time > 0.0 and past_end > tol.goal_time:
            goal.outcome = (GOAL_TOLERANCE_VIOLATED,
                            f"Aborted due to goal_time_tolerance exceeding by "
                            f"{past_end:.6f} seconds: {what}")
            self.goal = None
            self.stop(from_measured=(state[:N_JOINTS].copy(), state[N_JOINTS:].copy()))
