"""Benchmark of the single-pose conversions: the hand-written float paths of
:mod:`kr6_description.poses` against scipy ``Rotation`` in the same run.

The message conversions of one pose (a service request or response, ``/tf``) call
:func:`~kr6_description.poses.pose_from_floats` and
:func:`~kr6_description.poses.position_quaternion_floats`; everything batched goes
through scipy. A ratio above 1 is how many times slower scipy is for one pose.
Run with ``./kr6 bench poses``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from bench_kinematics_core import _per_call_us
from kr6_description import poses

SEED = 15
#: Different poses cycled through by the single-pose timings.
N_SINGLE = 2_000
#: Poses of the batched context figure.
N_BATCH = 100_000


def _scipy_pose_from_floats(px: float, py: float, pz: float, x: float, y: float, z: float,
                            w: float) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    X[:3, 3] = (px, py, pz)
    return X


def _scipy_position_quaternion(X: np.ndarray) -> tuple[float, ...]:
    quat = Rotation.from_matrix(X[:3, :3]).as_quat(canonical=True)
    return (*X[:3, 3].tolist(), *quat.tolist())


def run(report: Callable[[str], object] = print) -> dict[str, float]:
    """Print and return the per-call times (us) and the scipy / hand-written ratios."""
    rng = np.random.default_rng(SEED)
    quats = rng.normal(size=(N_SINGLE, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    values = [tuple(v) for v in np.column_stack([rng.uniform(-1, 1, (N_SINGLE, 3)),
                                                 quats]).tolist()]
    matrices = [poses.pose_from_floats(*v) for v in values]
    figures = {
        "pose_from_floats_us": _per_call_us(lambda v: poses.pose_from_floats(*v), values),
        "scipy_pose_from_quat_us": _per_call_us(lambda v: _scipy_pose_from_floats(*v),
                                                values),
        "position_quaternion_floats_us": _per_call_us(poses.position_quaternion_floats,
                                                      matrices),
        "scipy_position_quat_us": _per_call_us(_scipy_position_quaternion, matrices),
    }
    figures["ratio_pose_from_quat"] = (figures["scipy_pose_from_quat_us"]
                                       / figures["pose_from_floats_us"])
    figures["ratio_quat_from_pose"] = (figures["scipy_position_quat_us"]
                                       / figures["position_quaternion_floats_us"])
    R = poses.rotation_from_quaternion(np.resize(quats, (N_BATCH, 4)))
    figures["batch_quaternion_from_rotation_ns"] = 1e3 * _per_call_us(
        poses.quaternion_from_rotation, [R]) / N_BATCH
    for name, value in figures.items():
        report(f"{name:<40} {value:>10.3f}")
    return figures


if __name__ == "__main__":
    run()
