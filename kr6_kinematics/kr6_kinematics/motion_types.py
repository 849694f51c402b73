"""Programs and plans of the motion core: segment specs, the sampled plan, errors.

:class:`MotionSegment` is the Python mirror of ``kr6_interfaces/MotionSegment``;
:class:`MotionPlan` is what :class:`kr6_kinematics.motion.MotionPlanner` returns: joint
samples every ``dt`` plus what is needed to evaluate it at any time and to measure how far
a (planned or executed) joint trajectory is from the programmed Cartesian path. SI units,
rad; poses ``X_BT`` of tool0 T in base_link B.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Sequence

import numpy as np

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_path import CartesianPath

#: Streaming period (s): 250 Hz.
DEFAULT_DT = 0.004
#: Error codes of :class:`MotionPlanningError` (names of kr6_interfaces/ErrorCodes).
ERROR_CODES = ("INVALID_GOAL", "NO_IK_SOLUTION", "JOINT_LIMITS_VIOLATED")
#: Tolerances of the planner modules: joint positions (rad) at the limits, zero length (m).
LIMIT_TOLERANCE = 1e-9
LENGTH_TOLERANCE = 1e-9
#: Joint limits (v, a, j) of one segment: three (6,) arrays in rad/s, rad/s^2, rad/s^3.
JointLimits = tuple[np.ndarray, np.ndarray, np.ndarray]


class SegmentType(IntEnum):
    """Motion type, values as ``kr6_interfaces/MotionSegment``."""

    PTP = 0
    LIN = 1
    CIRC = 2


class MotionPlanningError(ValueError):
    """A program cannot be planned; ``code`` is in :data:`ERROR_CODES`, ``segment`` the index.

    The message names the segment and the offending point (xyz, s and fraction along).
    """

    def __init__(self, code: str, message: str, segment: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.segment = segment


@dataclass(frozen=True, eq=False)
class MotionSegment:
    """One motion of a program (mirrors ``kr6_interfaces/MotionSegment``).

    ``type`` PTP/LIN/CIRC; ``joint_target`` (6,) rad (PTP only, takes precedence over the
    pose); ``X_BT`` target pose of tool0 in base_link (4, 4); ``p_via`` (3,) m, CIRC
    auxiliary point in base_link; ``velocity_scaling`` and ``acceleration_scaling``
    fractions of the joint limits in (0, 1] (0 -> 1); ``cartesian_velocity`` TCP path
    speed for LIN/CIRC in m/s (0 -> the model's limit); ``blend_radius`` m (0 -> fine).
    """

    type: SegmentType
    X_BT: np.ndarray | None = None
    joint_target: np.ndarray | None = None
    p_via: np.ndarray | None = None
    velocity_scaling: float = 0.0
    acceleration_scaling: float = 0.0
    cartesian_velocity: float = 0.0
    blend_radius: float = 0.0

    @classmethod
    def ptp(cls, joint_target: np.ndarray | None = None, X_BT: np.ndarray | None = None,
            **options: float) -> "MotionSegment":
        """PTP to a joint target (rad) or to a tool0 pose."""
        return cls(SegmentType.PTP, X_BT=X_BT, joint_target=joint_target, **options)

    @classmethod
    def lin(cls, X_BT: np.ndarray, **options: float) -> "MotionSegment":
        """LIN to a tool0 pose."""
        return cls(SegmentType.LIN, X_BT=X_BT, **options)

    @classmethod
    def circ(cls, p_via: np.ndarray, X_BT: np.ndarray, **options: float) -> "MotionSegment":
        """CIRC through the point ``p_via`` (m) to a tool0 pose."""
        return cls(SegmentType.CIRC, X_BT=X_BT, p_via=p_via, **options)


@dataclass
class Piece:
    """One segment planned fine on its own time grid ``k dt`` (k = 0 .. n-1), before
    blending and assembly: samples q, v, a, j (n, 6), its ruckig ``duration`` (s), the
    joint ``limits`` (v, a, j) it was planned within, the requested blend radius (m)
    and, for LIN/CIRC, its path, the TCP positions ``p_BT`` (n, 3) and path speed."""

    index: int
    type: SegmentType
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    duration: float
    limits: JointLimits
    blend_requested: float
    path: CartesianPath | None = None
    p_BT: np.ndarray | None = None
    path_speed: float = math.nan
    slowed: bool = False


def end_at_rest(*rates: np.ndarray) -> None:
    """Zero the last row of each array (the end state, at rest up to ruckig's rounding)."""
    for x in rates:
        x[-1] = 0.0


def xyz_text(p: np.ndarray) -> str:
    """A position (3,) in m as text for error messages."""
    return "(" + ", ".join(f"{x:.4f}" for x in p) + ") m"


@dataclass(frozen=True, eq=False)
class PlannedSegment:
    """How one segment was planned.

    ``t_start``/``t_end`` (s): where its own samples begin and end in the plan (a blend
    lies between ``t_end`` of one segment and ``t_start`` of the next); ``duration`` (s)
    the exact (unrounded) duration of the segment planned fine; ``q_start``/``q_end``
    (6,) rad the programmed start and end configurations; ``blend_requested`` and
    ``blend_radius`` (m) the radius asked for and the one used into the next segment
    (0 = fine, also when a blend fell back to fine); ``path_length`` (m) the length of s
    (LIN/CIRC, 0 for PTP); ``path_speed`` (m/s) the path speed limit finally used and
    ``slowed`` whether the joint limits forced it (or a, j) below the Cartesian ones.
    """

    index: int
    type: SegmentType
    t_start: float
    t_end: float
    duration: float
    q_start: np.ndarray
    q_end: np.ndarray
    blend_requested: float
    blend_radius: float
    path_length: float
    path_speed: float
    slowed: bool


@dataclass(frozen=True, eq=False)
class MotionPlan:
    """A sampled joint trajectory: ``t`` (N,) s at ``k dt``; ``q, v, a, j`` (N, 6).

    ``segment_index`` (N,) the segment each sample belongs to (a blend sample belongs to
    the segment it leaves) and ``blend`` (N,) True inside a blend; ``segments`` one
    :class:`PlannedSegment` each; ``duration`` (s) the time of the last sample;
    ``max_path_deviation`` (m) the largest distance of a sampled tool0 position from its
    programmed line / circle (PTP segments do not count; blend samples count against the
    union of the two adjacent paths), NaN when the plan has no Cartesian path.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    segment_index: np.ndarray
    blend: np.ndarray
    segments: tuple[PlannedSegment, ...]
    duration: float
    max_path_deviation: float
    dt: float
    paths: tuple[CartesianPath | None, ...] = field(repr=False)
    kinematics: Kinematics = field(repr=False, compare=False)

    def evaluate(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, a) at time(s) t (s): (6,) each for a float, (M, 6) for an array.

        Cubic Hermite interpolation of q with v between samples (v from its derivative,
        a linear); exact at the sample times; clamped to [0, duration].
        """
        scalar = np.ndim(t) == 0
        times = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        if len(self.t) == 1:
            shape = (len(times), 6)
            out = tuple(np.broadcast_to(x[0], shape).copy() for x in (self.q, self.v, self.a))
        else:
            x = times / self.dt
            i = np.clip(np.floor(x + 1e-9).astype(int), 0, len(self.t) - 2)
            u = (x - i)[:, None]
            q0, q1, v0, v1 = self.q[i], self.q[i + 1], self.v[i], self.v[i + 1]
            h = self.dt
            q = ((2 * u ** 3 - 3 * u ** 2 + 1) * q0 + (u ** 3 - 2 * u ** 2 + u) * h * v0
                 + (-2 * u ** 3 + 3 * u ** 2) * q1 + (u ** 3 - u ** 2) * h * v1)
            v = ((6 * u ** 2 - 6 * u) * (q0 - q1) / h + (3 * u ** 2 - 4 * u + 1) * v0
                 + (3 * u ** 2 - 2 * u) * v1)
            a = (1 - u) * self.a[i] + u * self.a[i + 1]
            out = (q, v, a)
        return tuple(x[0] for x in out) if scalar else out

    def path_deviation(self, q: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """Distance (N,) m of tool0 at joint states ``q`` (N, 6) from the programmed path.

        ``t`` (N,) s are the plan times of the states (default: the plan's own sample
        times, N must then match). A state is compared with the path of the segment
        active at its time, inside a blend with the union of both adjacent paths; NaN
        where no Cartesian path is programmed (PTP segments, blends next to a PTP).
        """
        q = np.asarray(q, dtype=float).reshape(-1, 6)
        if t is None:
            if len(q) != len(self.t):
                raise ValueError(f"q has {len(q)} states but the plan {len(self.t)} samples; "
                                 f"pass their times t")
            index = np.arange(len(q))
        else:
            times = np.asarray(t, dtype=float).reshape(-1)
            if times.shape != (len(q),):
                raise ValueError(f"t: expected shape ({len(q)},), got {times.shape}")
            index = np.clip(np.rint(times / self.dt).astype(int), 0, len(self.t) - 1)
        return deviation_from_paths(self.kinematics, self.paths, self.segment_index[index],
                                    self.blend[index], q)


def path_deviation(plan: MotionPlan, q: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """:meth:`MotionPlan.path_deviation` as a function (m per state, NaN without a path)."""
    return plan.path_deviation(q, t)


def deviation_from_paths(kinematics: Kinematics, paths: Sequence[CartesianPath | None],
                         segment: np.ndarray, blend: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance (N,) of tool0 at q (N, 6) from the paths of ``segment`` (N,) (NaN: none)."""
    out = np.full(len(q), np.nan)
    if len(q) == 0 or all(p is None for p in paths):
        return out
    p_BT = kinematics.forward_kinematics_batch(q)[:, :3, 3]
    for k in np.unique(segment).tolist():
        path = paths[k]
        if path is None:
            continue
        own = (segment == k) & ~blend
        if np.any(own):
            out[own] = path.distance(p_BT[own])
        following = paths[k + 1] if k + 1 < len(paths) else None
        mixed = (segment == k) & blend
        if following is not None and np.any(mixed):
            out[mixed] = np.minimum(path.distance(p_BT[mixed]),
                                    following.distance(p_BT[mixed]))
    return out
