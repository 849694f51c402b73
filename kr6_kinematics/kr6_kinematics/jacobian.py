"""Geometric Jacobian, manipulability and singularity distances of the KR 6-2.

The geometric Jacobian ``J`` (6x6) maps joint rates to the spatial velocity of a frame
point, both in base_link: rows ``[v_BP_B; w_B]``, column i ``[z_i x (p_P - p_i); z_i]``
with ``z_i`` and ``p_i`` the axis and origin of URDF link_i.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from kr6_kinematics.fk import Geometry, chain_from_sincos, flange_batch, sincos

#: Default distance (rad) of q5 from 0 or +-pi that counts as near the wrist singularity.
WRIST_THRESHOLD = 0.05
#: Default distance (m) of the wrist centre from the A1 axis that counts as near the
#: shoulder singularity.
SHOULDER_THRESHOLD = 0.05
#: Default distance (rad) of q3 from the stretched / folded arm that counts as near the
#: elbow singularity.
ELBOW_THRESHOLD = 0.05


@dataclass(frozen=True)
class SingularityReport:
    """How close a configuration is to each singularity of the KR 6-2.

    * wrist: A4 and A6 aligned, ``sin q5 = 0``; ``wrist_distance`` (rad) is ``|q5|`` to
      the nearest multiple of pi;
    * shoulder: the wrist centre on the A1 axis (x = y = 0 in base_link);
      ``shoulder_distance`` (m) is its horizontal distance from that axis,
      ``|a1 + a2 c2 + a3 c23 + d4 s23|``;
    * elbow: arm stretched or folded (joint 2, joint 3 and the wrist centre collinear),
      ``q3 = atan2(d4, a3) - offset3`` or that plus pi; ``elbow_distance`` (rad) is q3 to
      the nearer of the two.

    Each flag is ``distance <= threshold``; the thresholds used are kept.
    """

    wrist: bool
    wrist_distance: float
    shoulder: bool
    shoulder_distance: float
    elbow: bool
    elbow_distance: float
    wrist_threshold: float
    shoulder_threshold: float
    elbow_threshold: float

    @property
    def any(self) -> bool:
        """True when any of the three singularities is within its threshold."""
        return self.wrist or self.shoulder or self.elbow


def geometric_jacobian_batch(g: Geometry, Q: np.ndarray, frame: int) -> np.ndarray:
    """Jacobians (N, 6, 6) of frame ``frame`` (0 base, 1..6 link_i, 7 flange, 8 tool0) at
    joint vectors Q (N, 6) rad, vectorised over N (the only Jacobian code of kr6).

    Columns of joints that do not move the frame are zero.
    """
    n = Q.shape[0]
    J = np.zeros((n, 6, 6))
    if frame == 0:
        return J
    moving = min(frame, 6)
    c, s = sincos(Q[:, :moving].T + np.asarray(g.theta_offset[:moving])[:, None])
    links = chain_from_sincos(g, list(zip(c, s)), moving)
    Z = np.empty((n, 3, moving))
    P = np.empty((n, 3, moving))
    for i, X in enumerate(links):
        Z[:, 0, i], Z[:, 1, i], Z[:, 2, i] = X[2], X[6], X[10]
        P[:, 0, i], P[:, 1, i], P[:, 2, i] = X[3], X[7], X[11]
    p = P[:, :, -1] if frame <= 6 else flange_batch(g, Q, frame == 8)[:, :3, 3]
    J[:, :3, :moving] = np.cross(Z, p[:, :, None] - P, axis=1)
    J[:, 3:, :moving] = Z
    return J


def singularity_distances(g: Geometry, Q: np.ndarray) -> np.ndarray:
    """Distances (N, 3) of joint vectors Q (N, 6) rad to the wrist (rad), shoulder (m)
    and elbow (rad) singularities, as defined in :class:`SingularityReport`."""
    T = Q + np.asarray(g.theta_offset)
    half = 0.5 * math.pi
    out = np.empty((Q.shape[0], 3))
    out[:, 0] = np.abs(np.remainder(T[:, 4] + half, math.pi) - half)
    t23 = T[:, 1] + T[:, 2]
    out[:, 1] = np.abs(g.a1 + g.a2 * np.cos(T[:, 1]) + g.a3 * np.cos(t23) + g.d4 * np.sin(t23))
    out[:, 2] = np.abs(np.remainder(T[:, 2] - g.elbow_angle + half, math.pi) - half)
    return out


def singularity_report(g: Geometry, q: Sequence[float],
                       wrist_threshold: float = WRIST_THRESHOLD,
                       shoulder_threshold: float = SHOULDER_THRESHOLD,
                       elbow_threshold: float = ELBOW_THRESHOLD) -> SingularityReport:
    """Distances to the wrist, shoulder and elbow singularities at joint vector q (6,) rad."""
    wrist, shoulder, elbow = singularity_distances(
        g, np.asarray(q, dtype=float).reshape(1, 6))[0].tolist()
    return SingularityReport(wrist=wrist <= wrist_threshold, wrist_distance=wrist,
                             shoulder=shoulder <= shoulder_threshold,
                             shoulder_distance=shoulder,
                             elbow=elbow <= elbow_threshold, elbow_distance=elbow,
                             wrist_threshold=wrist_threshold,
                             shoulder_threshold=shoulder_threshold,
                             elbow_threshold=elbow_threshold)
