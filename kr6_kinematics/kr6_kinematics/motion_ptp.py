"""PTP segments of the motion planner: one ruckig state-to-state profile in joint space.

All six axes time-synchronised (KRL PTP / RAPID MoveJ), from any current (q, v, a) to a
joint target at rest, within the segment's joint limits (v, a, j); the same profile from
a moving state serves preemption. :func:`stop_piece` brakes from (q, v, a) to rest with
ruckig's velocity interface. Sampled every ``dt`` s; rad, rad/s, rad/s^2, rad/s^3.
"""

from __future__ import annotations

import numpy as np
from ruckig import InputParameter

from kr6_kinematics.motion_profile import (ProfileError, calculate, make_input,
                                           make_stop_input, sample_grid)
from kr6_kinematics.motion_types import (JointLimits, MotionPlanningError, Piece,
                                         SegmentType, end_at_rest)


def ptp_input(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray,
              limits: JointLimits) -> InputParameter:
    """The ruckig ``InputParameter`` of a PTP from (q0, v0, a0) to q1 at rest."""
    return make_input(q0, v0, a0, q1, None, None, *limits)


def ptp_piece(k: int, q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray,
              limits: JointLimits, blend: float, dt: float) -> Piece:
    """Segment ``k``: the PTP from (q0, v0, a0) to q1, sampled every ``dt``."""
    inp = ptp_input(q0, v0, a0, q1, limits)
    try:
        traj = calculate(inp)
        _, q, v, a, j = sample_grid(traj, dt)
    except ProfileError as exc:
        raise MotionPlanningError("INVALID_GOAL", f"segment {k} (PTP): {exc}", k) from None
    q[-1] = q1
    end_at_rest(v, a, j)
    return Piece(k, SegmentType.PTP, q, v, a, j, traj.duration, limits, blend)


def stop_piece(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, limits: JointLimits,
               dt: float) -> Piece:
    """A jerk-limited stop from (q0, v0, a0) to v = 0, a = 0 within ``limits`` (a and j
    used), as a PTP-typed piece without a programmed path."""
    _, a_lim, j_lim = limits
    try:
        traj = calculate(make_stop_input(q0, v0, a0, a_lim, j_lim))
        _, qs, vs, accs, js = sample_grid(traj, dt)
    except ProfileError as exc:
        raise MotionPlanningError("INVALID_GOAL", f"stop: {exc}") from None
    end_at_rest(vs, accs, js)
    return Piece(0, SegmentType.PTP, qs, vs, accs, js, traj.duration, limits, 0.0)
