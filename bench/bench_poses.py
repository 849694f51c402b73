"""Benchmark of the single-pose conversions: the hand-written float paths of
:mod:`kr6_description.poses` against scipy ``Rotation`` in the same run.

The message conversions of one pose (a service request or response, ``/tf``) call
:func:`~kr6_description.poses.pose_from_floats` and
:func:`~kr6_description.poses.position_quaternion_floats`; everything batched goes
through scipy. A ratio above 1 is how many times slower scipy is for one pose. Also
what ``import scipy.spatial.transform`` adds to a fresh process that has numpy (time and
resident memory, median of :data:`IMPORT_RUNS` processes): why a node that converts only
single poses (every model's tool and fixed joints at start) never imports scipy.
Run with ``./kr6 bench poses``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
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
#: Fresh processes timed for the import cost.
IMPORT_RUNS = 5
_IMPORT_CODE = ("import os, time, numpy\n"
                "page = os.sysconf('SC_PAGE_SIZE')\n"
                "rss = lambda: int(open('/proc/self/statm').read().split()[1]) * page\n"
                "r0, t0 = rss(), time.perf_counter()\n"
                "import scipy.spatial.transform\n"
                "print(time.perf_counter() - t0, (rss() - r0) / 2**20)\n")


def import_cost() -> tuple[float, float]:
    """(s, MB): median time and resident-memory growth of importing scipy's Rotation in
    a fresh process (after numpy, which every node has)."""
    runs = [subprocess.run([sys.executable, "-c", _IMPORT_CODE], check=True, timeout=120,
                           capture_output=True, text=True).stdout.split()
            for _ in range(IMPORT_RUNS)]
    return (statistics.median(float(t) for t, _ in runs),
            statistics.median(float(m) for _, m in runs))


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
    figures["scipy_import_s"], figures["scipy_import_mb"] = import_cost()
    for name, value in figures.items():
        report(f"{name:<40} {value:>10.3f}")
    return figures


if __name__ == "__main__":
    run()
