"""Programmed Cartesian paths of tool0 for LIN and CIRC segments (pure geometry).

A path maps the path parameter ``s`` in [0, ``length``] (m) to a pose ``X_BT(s)`` of
tool0 T in base_link B. Position and orientation share the normalised parameter
``sigma = s / length``:

* position: the straight line ``p_BT(sigma) = p0 + sigma (p1 - p0)`` (LIN) or the circle
  arc through start, via and end at the constant angular rate ``sigma * angle`` (CIRC);
* orientation: quaternion slerp from start to end, written with rotation matrices as
  ``R_BT(sigma) = R0 Exp(sigma theta k)`` where ``theta k`` is the rotation vector of
  ``R0^T R1`` with ``theta`` in [0, pi] (the shorter way round); ``Exp`` and the rotation
  vector are scipy ``Rotation.from_rotvec`` / ``as_rotvec``.

``length = max(arc length, rho * theta)``: ``s`` is the arc length of tool0 unless the
reorientation dominates; then (and for a pure reorientation) it is the *equivalent
length* ``rho * theta`` with ``rho`` (m/rad) the planner's orientation radius, so that
a path speed ``ds/dt`` turns tool0 at most at ``ds/dt / rho`` rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kr6_description.poses import scipy_rotation

#: Shorter paths, circle radii, via-point distances and rotations are "zero" (m, rad).
GEOMETRY_TOLERANCE = 1e-9
#: Smallest sine of the angle at the via point of a CIRC (start, via and end collinear).
COLLINEAR_TOLERANCE = 1e-6


class PathError(ValueError):
    """The path geometry is degenerate (e.g. CIRC with collinear points)."""


@dataclass(frozen=True)
class CartesianPath:
    """A LIN (``kind`` 'LIN') or CIRC ('CIRC') path of tool0 in base_link.

    ``X_start``, ``X_end`` poses (4x4, m); ``length`` the range of s (m);
    ``position_length`` the arc length of tool0 (m); ``rotation_angle`` theta (rad) and
    ``axis_B`` the slerp axis in base_link; for CIRC ``centre``, ``radius``, the in-plane
    unit vectors ``u`` (towards the start) and ``w`` (direction of travel at the start),
    the plane normal ``normal`` and the swept ``arc_angle`` (rad).
    """

    kind: str
    X_start: np.ndarray
    X_end: np.ndarray
    length: float
    position_length: float
    rotation_angle: float
    axis_B: np.ndarray
    centre: np.ndarray | None = None
    radius: float = 0.0
    u: np.ndarray | None = None
    w: np.ndarray | None = None
    normal: np.ndarray | None = None
    arc_angle: float = 0.0

    @classmethod
    def line(cls, X_start: np.ndarray, X_end: np.ndarray, rho: float) -> "CartesianPath":
        """Straight line from ``X_start`` to ``X_end``; ``rho`` (m/rad) orientation radius."""
        p0, p1 = X_start[:3, 3], X_end[:3, 3]
        theta, axis_B = cls._slerp_axis(X_start, X_end)
        position_length = float(np.linalg.norm(p1 - p0))
        return cls("LIN", X_start, X_end, max(position_length, rho * theta), position_length,
                   theta, axis_B)

    @classmethod
    def circle(cls, X_start: np.ndarray, p_via: np.ndarray, X_end: np.ndarray,
               rho: float) -> "CartesianPath":
        """Arc from ``X_start`` through ``p_via`` (3,) to ``X_end``; raises :class:`PathError`."""
        p0, p1 = X_start[:3, 3], X_end[:3, 3]
        pv = np.asarray(p_via, dtype=float)
        a, b = p0 - pv, p1 - pv
        cross = np.cross(a, b)
        na, nb, nc = np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(cross)
        if min(na, nb, np.linalg.norm(p1 - p0)) < GEOMETRY_TOLERANCE:
            raise PathError("start, via and end points must be distinct")
        if nc < COLLINEAR_TOLERANCE * na * nb:
            raise PathError("start, via and end points are collinear (no unique circle)")
        centre = pv + np.cross(na ** 2 * b - nb ** 2 * a, cross) / (2.0 * nc ** 2)
        radius = float(np.linalg.norm(p0 - centre))
        normal = np.cross(pv - p0, p1 - p0)
        normal /= np.linalg.norm(normal)
        u = (p0 - centre) / radius
        w = np.cross(normal, u)
        arc_angle = cls._angle_in_plane(p1 - centre, u, w)
        if cls._angle_in_plane(pv - centre, u, w) > arc_angle:
            w, normal = -w, -normal
            arc_angle = 2.0 * math.pi - arc_angle
        theta, axis_B = cls._slerp_axis(X_start, X_end)
        position_length = radius * arc_angle
        return cls("CIRC", X_start, X_end, max(position_length, rho * theta), position_length,
                   theta, axis_B, centre, radius, u, w, normal, arc_angle)

    @staticmethod
    def _angle_in_plane(d: np.ndarray, u: np.ndarray, w: np.ndarray) -> float:
        return float(np.arctan2(d @ w, d @ u) % (2.0 * math.pi))

    @staticmethod
    def _slerp_axis(X_start: np.ndarray, X_end: np.ndarray) -> tuple[float, np.ndarray]:
        R0 = X_start[:3, :3]
        vec = scipy_rotation().from_matrix(R0.T @ X_end[:3, :3]).as_rotvec()
        theta = float(np.linalg.norm(vec))
        if theta < GEOMETRY_TOLERANCE:
            return 0.0, np.array([0.0, 0.0, 1.0])
        return theta, R0 @ (vec / theta)

    def sigma(self, s: np.ndarray) -> np.ndarray:
        """Normalised parameter s / length, clipped to [0, 1]."""
        if self.length <= 0.0:
            return np.zeros_like(np.asarray(s, dtype=float))
        return np.clip(np.asarray(s, dtype=float) / self.length, 0.0, 1.0)

    def positions(self, s: np.ndarray) -> np.ndarray:
        """``p_BT(s)`` (N, 3) in m."""
        sigma = self.sigma(s)
        p0 = self.X_start[:3, 3]
        if self.kind == "LIN":
            return p0 + sigma[:, None] * (self.X_end[:3, 3] - p0)
        phi = sigma * self.arc_angle
        return self.centre + self.radius * (np.cos(phi)[:, None] * self.u
                                            + np.sin(phi)[:, None] * self.w)

    def poses(self, s: np.ndarray) -> np.ndarray:
        """``X_BT(s)`` (N, 4, 4)."""
        sigma = self.sigma(s)
        X = np.zeros((sigma.size, 4, 4))
        R0 = self.X_start[:3, :3]
        axis_T = R0.T @ self.axis_B
        X[:, :3, :3] = R0 @ scipy_rotation().from_rotvec(
            (sigma * self.rotation_angle)[:, None] * axis_T).as_matrix()
        X[:, :3, 3] = self.positions(s)
        X[:, 3, 3] = 1.0
        return X

    def twist_rates(self, s: np.ndarray) -> np.ndarray:
        """``d(v, omega)/ds`` (N, 6) of tool0 in base_link: [dp/ds (1); d(angle)/ds (rad/m)].

        Multiplied by ``ds/dt`` it is the spatial velocity the geometric Jacobian maps to.
        """
        sigma = self.sigma(s)
        n = sigma.size
        out = np.empty((n, 6))
        scale = 1.0 / self.length if self.length > 0.0 else 0.0
        if self.kind == "LIN":
            out[:, :3] = (self.X_end[:3, 3] - self.X_start[:3, 3]) * scale
        else:
            phi = sigma * self.arc_angle
            rate = self.radius * self.arc_angle * scale
            out[:, :3] = rate * (-np.sin(phi)[:, None] * self.u + np.cos(phi)[:, None] * self.w)
        out[:, 3:] = self.axis_B * (self.rotation_angle * scale)
        return out

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Distance (N,) in m of points ``p_BP`` (N, 3) from the programmed path."""
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        p0 = self.X_start[:3, 3]
        if self.kind == "LIN":
            d = self.X_end[:3, 3] - p0
            dd = float(d @ d)
            t = np.zeros(len(p)) if dd <= 0.0 else np.clip((p - p0) @ d / dd, 0.0, 1.0)
            return np.linalg.norm(p - p0 - t[:, None] * d, axis=1)
        rel = p - self.centre
        height = rel @ self.normal
        x, y = rel @ self.u, rel @ self.w
        phi = np.arctan2(y, x) % (2.0 * math.pi)
        on_arc = phi <= self.arc_angle
        to_circle = np.hypot(height, np.hypot(x, y) - self.radius)
        ends = np.minimum(np.linalg.norm(p - p0, axis=1),
                          np.linalg.norm(p - self.X_end[:3, 3], axis=1))
        return np.where(on_arc, to_circle, ends)

    def radial_errors(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CIRC only: (distance from the centre minus radius, distance from the plane) (N,)."""
        rel = np.asarray(p, dtype=float).reshape(-1, 3) - self.centre
        return np.linalg.norm(rel, axis=1) - self.radius, rel @ self.normal
