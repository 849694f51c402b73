"""Benchmark of the kinematics core: single-call FK/IK time, batched throughput, Pinocchio.

Run with the workspace on the path, e.g.
``./kr6 exec -- python bench/bench_kinematics_core.py`` or
``PYTHONPATH=kr6_description:kr6_kinematics .venv/bin/python bench/bench_kinematics_core.py``.
:func:`run_core` is reused by the ROS round-trip benchmark.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_kinematics import Kinematics

SEED = 2024
#: Poses per batched call (the issue's N).
N_BATCH = 100_000
#: Different configurations cycled through by the single-call timings.
N_SINGLE = 1_000
#: Configurations of the Pinocchio baseline loop.
N_PINOCCHIO = 20_000
#: Repeats of every timing; the fastest is reported (the least disturbed by other load).
REPEATS = 7

FK_SINGLE_TARGET_US = 10.0
IK_SINGLE_TARGET_US = 50.0
FK_BATCH_TARGET = 3e6
IK_BATCH_TARGET = 1e6


@dataclass(frozen=True)
class Measurement:
    """One benchmark figure; ``target`` and ``passed`` are None for context-only figures."""

    name: str
    value: float
    unit: str
    target: str | None = None
    passed: bool | None = None

    def line(self) -> str:
        """One printable line: name, value, unit and PASS/FAIL against the target."""
        text = f"{self.name:<44} {self.value:>14,.2f} {self.unit:<8}"
        if self.target is not None:
            text += f" target {self.target:<12} {'PASS' if self.passed else 'FAIL'}"
        return text


def _fastest(function: Callable[[], object], repeats: int = REPEATS) -> float:
    """Fastest wall time (s) of ``repeats`` calls of ``function``, GC paused."""
    best = float("inf")
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            start = time.perf_counter()
            function()
            best = min(best, time.perf_counter() - start)
    finally:
        if enabled:
            gc.enable()
    return best


def _per_call_us(function: Callable[[object], object], items: Sequence[object]) -> float:
    """Fastest mean time (us) of one call of ``function`` over all ``items``."""
    def loop() -> None:
        for item in items:
            function(item)
    return _fastest(loop) / len(items) * 1e6


def _enumeration_us(kin: Kinematics, Q: np.ndarray) -> tuple[float, float]:
    """(C kernel, Python reference) time (us) of the single-pose IK's branch enumeration.

    The flange pose at every row of Q (N, 6), seeded with that row; the two return the
    same values bit for bit (kr6_kinematics/test/test_ik_kernel.py).
    """
    solver = kin._ik
    flange = kin.forward_kinematics_batch(Q, link="flange")
    args = [(pose, pose, False, tuple(q), False)
            for pose, q in zip(map(kin._pose_values, flange), Q)]
    kernel = solver._entries
    reference = solver.entries_reference
    return (_per_call_us(lambda a: kernel(*a), args),
            _per_call_us(lambda a: reference(*a), args))


def _with_python_formulation(kin: Kinematics, function: Callable[[], float]) -> float:
    """``function()`` with the single-pose IK running its Python formulation (the branch
    enumeration ``entries_reference`` and ``solutions_reference``) instead of the C
    kernel."""
    solver = kin._ik
    kernel = solver._entries, solver._solutions
    solver._entries, solver._solutions = solver.entries_reference, solver.solutions_reference
    try:
        return function()
    finally:
        solver._entries, solver._solutions = kernel


def run_core(report: Callable[[str], object] = print, n_batch: int = N_BATCH
             ) -> list[Measurement]:
    """Measure the kinematics core and ``report`` one line per figure; return them all."""
    kin = Kinematics()
    rng = np.random.default_rng(SEED)
    model = kin.model
    Q_single = rng.uniform(model.q_min, model.q_max, size=(N_SINGLE, 6))
    q_list = list(Q_single)
    X_list = list(kin.forward_kinematics_batch(Q_single))
    pairs = list(zip(X_list, q_list))
    Q_batch = rng.uniform(model.q_min, model.q_max, size=(n_batch, 6))
    X_batch = kin.forward_kinematics_batch(Q_batch)

    fk_us = _per_call_us(kin.forward_kinematics, q_list)
    ik_us = _per_call_us(lambda pair: kin.inverse_kinematics(pair[0], seed=pair[1]), pairs)
    ik_noseed_us = _per_call_us(kin.inverse_kinematics, X_list)
    ik_python_us = _with_python_formulation(kin, lambda: _per_call_us(
        lambda pair: kin.inverse_kinematics(pair[0], seed=pair[1]), pairs))
    n_solutions = np.mean([len(kin.inverse_kinematics(X, seed=q).solutions)
                           for X, q in pairs])
    fk_rate = n_batch / _fastest(lambda: kin.forward_kinematics_batch(Q_batch))
    ik_rate = n_batch / _fastest(lambda: kin.inverse_kinematics_batch(X_batch))

    enum_c_us, enum_py_us = _enumeration_us(kin, Q_single)

    pin_model = build_pinocchio_model(model)
    data = pin_model.createData()
    tool0 = pin_model.getFrameId(model.tool_frame)
    Q_pin = list(Q_batch[:N_PINOCCHIO])

    def pin_frames(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(pin_model, data, q)
        return data.oMf[tool0].homogeneous

    def pin_joints(q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(pin_model, data, q)
        return data.oMi[6].homogeneous

    pin_frames_us = _per_call_us(pin_frames, Q_pin)
    pin_joints_us = _per_call_us(pin_joints, Q_pin)
    check = max(np.max(np.abs(kin.forward_kinematics(q) - pin_frames(q))) for q in Q_pin[:100])

    results = [
        Measurement("FK single call, tool0", fk_us, "us", f"<= {FK_SINGLE_TARGET_US:g} us",
                    fk_us <= FK_SINGLE_TARGET_US),
        Measurement("IK single call, all solutions, seeded", ik_us, "us",
                    f"<= {IK_SINGLE_TARGET_US:g} us", ik_us <= IK_SINGLE_TARGET_US),
        Measurement("IK single call, all solutions, no seed", ik_noseed_us, "us",
                    f"<= {IK_SINGLE_TARGET_US:g} us", ik_noseed_us <= IK_SINGLE_TARGET_US),
        Measurement("  the same, Python formulation of the kernel", ik_python_us, "us"),
        Measurement("  C kernel speed-up of the IK single call", ik_python_us / ik_us, "x"),
        Measurement("IK solutions per pose (mean)", float(n_solutions), "count"),
        Measurement(f"FK batched, N = {n_batch:,}", fk_rate, "poses/s",
                    f">= {FK_BATCH_TARGET:.0e}", fk_rate >= FK_BATCH_TARGET),
        Measurement(f"IK batched, N = {n_batch:,}, 8 branches", ik_rate, "poses/s",
                    f">= {IK_BATCH_TARGET:.0e}", ik_rate >= IK_BATCH_TARGET),
        Measurement("IK branch enumeration, C kernel", enum_c_us, "us"),
        Measurement("IK branch enumeration, Python reference", enum_py_us, "us"),
        Measurement("  C kernel speed-up vs Python reference", enum_py_us / enum_c_us, "x"),
        Measurement("Pinocchio framesForwardKinematics + oMf", pin_frames_us, "us"),
        Measurement("Pinocchio forwardKinematics + oMi", pin_joints_us, "us"),
        Measurement("  kr6 single FK speed-up vs Pinocchio frames", pin_frames_us / fk_us,
                    "x"),
        Measurement("  kr6 batched FK speed-up vs Pinocchio loop",
                    fk_rate * pin_frames_us * 1e-6, "x"),
        Measurement("  max |kr6 FK - Pinocchio FK|", check, "m or 1"),
    ]
    for measurement in results:
        report(measurement.line())
    return results


if __name__ == "__main__":
    measurements = run_core()
    failed = [m.name for m in measurements if m.passed is False]
    print("all targets met" if not failed else f"targets missed: {', '.join(failed)}")
