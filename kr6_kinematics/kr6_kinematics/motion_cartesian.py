"""LIN / CIRC segments of the motion planner: Cartesian paths timed within the joint limits.

tool0 follows the line / the circle through start, via and end (:mod:`kr6_kinematics.
motion_path`), the orientation slerped start to end. The path parameter s (m, arc length
or the equivalent length of a reorientation) is timed by a 1-DoF ruckig profile under
the Cartesian limits (``cartesian_velocity``; :data:`CARTESIAN_ACCELERATION_TIME`,
:data:`CARTESIAN_JERK_TIME`) and then slowed segment-wise until every joint respects its
limits, with ``q' = J^-1 dX/ds`` (IK on one branch), q'' and q''' by finite differences
on a :data:`GRID_STEP` grid and ``v = q' s.``, ``a = q' s.. + q'' s.^2``,
``j = q' s... + 3 q'' s. s.. + q''' s.^3``. The final samples come from the exact IK at
every period and are checked again (values and finite differences). A segment is
rejected at its first problem along the path: out of the workspace (NO_IK_SOLUTION),
near a singularity, an IK branch change or a joint-rate blow-up (INVALID_GOAL), outside
the joint limits (JOINT_LIMITS_VIOLATED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ruckig import Trajectory

from kr6_description.poses import wrap_angle
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_path import CartesianPath
from kr6_kinematics.motion_profile import ProfileError, calculate, make_input, sample_grid
from kr6_kinematics.motion_types import (LENGTH_TOLERANCE, LIMIT_TOLERANCE, JointLimits,
                                         MotionPlanningError, Piece, SegmentType,
                                         end_at_rest, xyz_text)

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


@dataclass
class Grid:
    """q(s) and its s-derivatives on the geometry grid of a LIN/CIRC."""

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    branch: int


def interp_rows(x: np.ndarray, Y: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of the rows of Y (n, m) at xi (N,): (N, m)."""
    i = np.clip(np.searchsorted(x, xi, side="right") - 1, 0, len(x) - 2)
    w = ((xi - x[i]) / (x[i + 1] - x[i]))[:, None]
    return (1.0 - w) * Y[i] + w * Y[i + 1]


class CartesianTiming:
    """Plans LIN / CIRC pieces (module docstring) for one robot + tool (``kinematics``).

    ``dt`` (s) the sampling period; ``cartesian_acceleration`` (m/s^2) and
    ``cartesian_jerk`` (m/s^3) the path limits at scaling 1; ``*_threshold`` the
    singularity distances (rad, m, rad) within which a path is rejected.
    """

    def __init__(self, kinematics: Kinematics, dt: float, cartesian_acceleration: float,
                 cartesian_jerk: float, wrist_threshold: float, shoulder_threshold: float,
                 elbow_threshold: float) -> None:
        self.kinematics = kinematics
        self.model = kinematics.model
        self.dt = dt
        self.q_min = np.asarray(self.model.q_min, dtype=float)
        self.q_max = np.asarray(self.model.q_max, dtype=float)
        self.cartesian_acceleration = cartesian_acceleration
        self.cartesian_jerk = cartesian_jerk
        self.wrist_threshold = wrist_threshold
        self.shoulder_threshold = shoulder_threshold
        self.elbow_threshold = elbow_threshold

    def _fail_at(self, code: str, k: int, kind: SegmentType, path: CartesianPath, s: float,
                 what: str) -> MotionPlanningError:
        p = path.positions(np.array([s]))[0]
        fraction = s / path.length if path.length > 0 else 0.0
        return MotionPlanningError(
            code, f"segment {k} ({kind.name}): {what} at s = {s:.4f} m "
                  f"({100 * fraction:.1f} % along), p_BT = {xyz_text(p)}", k)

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
        J = self.kinematics.jacobian_batch(Q)
        return np.linalg.solve(J, path.twist_rates(s)[:, :, None])[:, :, 0]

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

    def _grid(self, k: int, kind: SegmentType, path: CartesianPath, q0: np.ndarray) -> Grid:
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
        return Grid(s, Q, dq, ddq, dddq, branch)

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

    def _ratios(self, v: np.ndarray, a: np.ndarray, j: np.ndarray, limits: JointLimits,
                finite_differences: bool) -> np.ndarray:
        """Largest |v|, |a|, |j| over the joint limits (3,); with finite differences of v, a."""
        v_lim, a_lim, j_lim = limits
        ratios = np.array([np.max(np.abs(v) / v_lim), np.max(np.abs(a) / a_lim),
                           np.max(np.abs(j) / j_lim)])
        if finite_differences and len(v) > 1:
            ratios[1] = max(ratios[1], np.max(np.abs(np.diff(v, axis=0)) / (a_lim * self.dt)))
            ratios[2] = max(ratios[2], np.max(np.abs(np.diff(a, axis=0)) / (j_lim * self.dt)))
        return ratios

    def plan(self, k: int, kind: SegmentType, path: CartesianPath, q0: np.ndarray,
             speed: float, acceleration_scaling: float, limits: JointLimits,
             blend: float) -> Piece:
        """Segment ``k`` of type ``kind`` along ``path`` from q0 (at rest) at the path
        speed ``speed`` (m/s), within ``limits`` and the Cartesian limits times
        ``acceleration_scaling``; raises :class:`MotionPlanningError` at its first problem.
        """
        if path.length <= LENGTH_TOLERANCE:
            zero = np.zeros((1, 6))
            return Piece(k, kind, q0[None, :].copy(), zero, zero.copy(), zero.copy(), 0.0,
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
                dq = interp_rows(grid.s, grid.dq, s)
                ddq = interp_rows(grid.s, grid.ddq, s)
                dddq = interp_rows(grid.s, grid.dddq, s)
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
        end_at_rest(v, a, j)
        return Piece(k, kind, q, v, a, j, traj.duration, limits, blend, path,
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

    def _exact_samples(self, k: int, kind: SegmentType, path: CartesianPath, grid: Grid,
                       s: np.ndarray, sd: np.ndarray, sdd: np.ndarray,
                       sddd: np.ndarray) -> tuple[np.ndarray, ...]:
        """IK at every sample (on the grid's branch) and the joint v, a, j there."""
        q_ref = interp_rows(grid.s, grid.q, s)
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
        ddq = interp_rows(grid.s, grid.ddq, s)
        dddq = interp_rows(grid.s, grid.dddq, s)
        v, a, j = self._joint_motion(dq, ddq, dddq, sd, sdd, sddd)
        return q, v, a, j
