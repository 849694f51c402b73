"""Blending of the motion planner: corners rounded by joint-space ruckig profiles.

With ``blend_radius`` > 0 (like RAPID zN / KRL C_DIS), between the time the TCP enters
the sphere of that radius around the corner and the time it leaves it on the next
segment, both fine segments are replaced by one ruckig joint-space state-to-state
profile (position, velocity and acceleration continuous, limits guaranteed by ruckig);
accepted when every blend sample stays within the radius of the corner (so also within
it of both programmed paths) and within the joint limits, otherwise the radius is halved
(:data:`BLEND_ATTEMPTS` tries in all) and finally the corner is run fine. The radius is
capped at half of either segment's TCP path length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_profile import ProfileError, calculate, make_input, sample
from kr6_kinematics.motion_types import LENGTH_TOLERANCE, LIMIT_TOLERANCE, JointLimits, Piece

#: Halvings of a blend radius tried before a corner is run fine.
BLEND_ATTEMPTS = 4
#: Distance (m) a blend sample may exceed the radius by (rounding).
BLEND_TOLERANCE = 1e-9


@dataclass
class Blend:
    """A blend from sample ``i_in`` of one piece to sample ``i_out`` of the next."""

    radius: float
    i_in: int
    i_out: int
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


class Blender:
    """Blends the corners of a program of pieces (module docstring) for ``kinematics``,
    sampled every ``dt`` s."""

    def __init__(self, kinematics: Kinematics, dt: float) -> None:
        self.kinematics = kinematics
        self.dt = dt
        self.q_min = np.asarray(kinematics.model.q_min, dtype=float)
        self.q_max = np.asarray(kinematics.model.q_max, dtype=float)

    def _tcp(self, piece: Piece) -> np.ndarray:
        if piece.p_BT is None:
            piece.p_BT = self.kinematics.forward_kinematics_batch(piece.q)[:, :3, 3]
        return piece.p_BT

    def _tcp_length(self, piece: Piece) -> float:
        if piece.path is not None:
            return piece.path.position_length
        p = self._tcp(piece)
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    def blends(self, pieces: list[Piece]) -> list[Blend | None]:
        """The blend after each piece (None: the corner is run fine, and after the last)."""
        blends: list[Blend | None] = []
        first_free = 0
        for k in range(len(pieces)):
            blend = None
            if k + 1 < len(pieces) and pieces[k].blend_requested > 0.0:
                blend = self._blend(pieces[k], pieces[k + 1], first_free)
            blends.append(blend)
            first_free = blend.i_out if blend is not None else 0
        return blends

    def _blend(self, before: Piece, after: Piece, first_free: int) -> Blend | None:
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

    def _blend_profile(self, before: Piece, after: Piece, i_in: int, i_out: int,
                       limits: JointLimits) -> Blend | None:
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
        return Blend(0.0, i_in, i_out, q, v, a, j)

    def _blend_ok(self, blend: Blend, corner: np.ndarray, radius: float) -> bool:
        """Within the joint limits and every TCP sample within ``radius`` of the corner.

        The corner lies on both programmed paths, so the blend then also stays within
        ``radius`` of them.
        """
        if np.any(blend.q < self.q_min - LIMIT_TOLERANCE) or np.any(
                blend.q > self.q_max + LIMIT_TOLERANCE):
            return False
        p = self.kinematics.forward_kinematics_batch(blend.q)[:, :3, 3]
        return bool(np.all(np.linalg.norm(p - corner, axis=1) <= radius + BLEND_TOLERANCE))
