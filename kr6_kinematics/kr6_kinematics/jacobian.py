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

from kr6_kinematics.fk import Geometry, chain_from_sincos, tool_scalar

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


def geometric_jacobian(g: Geometry, t: Sequence[float], frame: int) -> np.ndarray:
    """6x6 Jacobian of frame ``frame`` (0 base, 1..6 link_i, 7 flange, 8 tool0) at DH angles t.

    Columns of joints that do not move the frame are zero.
    """
    cs = [(math.cos(x), math.sin(x)) for x in t]
    links = np.array(chain_from_sincos(g, cs, 6)).reshape(6, 3, 4)
    if frame == 0:
        return np.zeros((6, 6))
    if frame <= 6:
        moving, p = frame, links[frame - 1, :, 3]
    else:
        moving = 6
        p = np.array(tool_scalar(g, *t, tool=frame == 8)).reshape(3, 4)[:, 3]
    Z = links[:moving, :, 2]
    P = links[:moving, :, 3]
    J = np.zeros((6, 6))
    J[:3, :moving] = np.cross(Z, p - P).T
    J[3:, :moving] = Z.T
    return J


def singularity_report(g: Geometry, t: Sequence[float],
                       wrist_threshold: float = WRIST_THRESHOLD,
                       shoulder_threshold: float = SHOULDER_THRESHOLD,
                       elbow_threshold: float = ELBOW_THRESHOLD) -> SingularityReport:
    """Distances to the wrist, shoulder and elbow singularities at DH angles t."""
    wrist = abs(math.remainder(t[4], math.pi))
    t23 = t[1] + t[2]
    shoulder = abs(g.a1 + g.a2 * math.cos(t[1]) + g.a3 * math.cos(t23)
                   + g.d4 * math.sin(t23))
    elbow = abs(math.remainder(t[2] - g.elbow_angle, math.pi))
    return SingularityReport(wrist=wrist <= wrist_threshold, wrist_distance=wrist,
                             shoulder=shoulder <= shoulder_threshold,
                             shoulder_distance=shoulder,
                             elbow=elbow <= elbow_threshold, elbow_distance=elbow,
                             wrist_threshold=wrist_threshold,
                             shoulder_threshold=shoulder_threshold,
                             elbow_threshold=elbow_threshold)
