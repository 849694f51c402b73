"""Assembly of the motion planner: pieces and blends joined into one sampled plan."""

from __future__ import annotations

import math

import numpy as np

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion_blend import Blend
from kr6_kinematics.motion_types import MotionPlan, Piece, PlannedSegment, deviation_from_paths


def assemble(pieces: list[Piece], blends: list[Blend | None], dt: float,
             kinematics: Kinematics) -> MotionPlan:
    """One :class:`MotionPlan` sampled every ``dt`` s of the pieces and the blends
    between them (``blends[k]`` after piece k, None: fine); later pieces are shifted
    in time, every array is read-only."""
    parts: list[tuple[np.ndarray, ...]] = []
    seg_parts, blend_parts, infos = [], [], []
    count = 0
    for k, piece in enumerate(pieces):
        blend = blends[k]
        if k == 0:
            lo, t_start = 0, 0.0
        elif blends[k - 1] is None:
            lo, t_start = 1, (count - 1) * dt
        else:
            lo, t_start = blends[k - 1].i_out, count * dt
        stop = blend.i_in if blend is not None else len(piece.q) - 1
        rows = slice(lo, stop + 1)
        n = max(stop + 1 - lo, 0)
        parts.append((piece.q[rows], piece.v[rows], piece.a[rows], piece.j[rows]))
        seg_parts.append(np.full(n, k))
        blend_parts.append(np.zeros(n, dtype=bool))
        count += n
        t_end = (count - 1) * dt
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
    deviation = deviation_from_paths(kinematics, paths, segment_index, blend_mask, q)
    finite = np.isfinite(deviation)
    t = dt * np.arange(len(q))
    for x in (t, q, v, a, j, segment_index, blend_mask):
        x.setflags(write=False)
    return MotionPlan(t=t, q=q, v=v, a=a, j=j, segment_index=segment_index,
                      blend=blend_mask, segments=tuple(infos), duration=float(t[-1]),
                      max_path_deviation=float(np.max(deviation[finite])) if np.any(finite)
                      else math.nan,
                      dt=dt, paths=paths, kinematics=kinematics)
