"""Benchmark of the motion planning core (no ROS): planning time per segment type.

Run in the workspace environment, e.g. ``./kr6 exec -- python bench/bench_motion_core.py``
(or with ``PYTHONPATH=kr6_description:kr6_kinematics``). Times are the best of
``REPEATS`` timeit runs; ruckig's own 6-DoF ``calculate`` is the baseline. Every plan
includes its sampling at the 4 ms streaming period and the final limit checks.
"""

from __future__ import annotations

import timeit
from dataclasses import dataclass
from typing import Callable

import numpy as np
from ruckig import Result, Ruckig, Trajectory

from kr6_kinematics import Kinematics
from kr6_kinematics.motion import MotionPlanner, MotionSegment

#: Targets (ms): a PTP, a 0.5 m LIN, a CIRC (same budget as the LIN) and a blended
#: program (per segment).
PTP_TARGET_MS = 1.0
LIN_TARGET_MS = 20.0
CIRC_TARGET_MS = 20.0
PROGRAM_TARGET_MS_PER_SEGMENT = 20.0
REPEATS = 5
#: Start configuration (rad) of every benchmark motion.
Q_START = np.array([0.0, -1.2, 1.0, 0.4, 0.9, -0.5])


@dataclass(frozen=True)
class MotionBenchmark:
    """Planning times (ms; ruckig baseline in us) and what was planned."""

    ruckig_calculate_us: float
    ptp_ms: float
    ptp_pose_ms: float
    lin_ms: float
    circ_ms: float
    program_ms: float
    program_segments: int
    lin_duration: float
    circ_duration: float
    program_duration: float

    @property
    def passed(self) -> dict[str, bool]:
        """PASS/FAIL per target."""
        return {"ptp": self.ptp_ms <= PTP_TARGET_MS, "lin": self.lin_ms <= LIN_TARGET_MS,
                "circ": self.circ_ms <= CIRC_TARGET_MS,
                "program": self.program_ms / self.program_segments
                <= PROGRAM_TARGET_MS_PER_SEGMENT}


def _best_ms(call: Callable[[], object], number: int) -> float:
    return min(timeit.repeat(call, number=number, repeat=REPEATS)) / number * 1e3


def _shifted(X: np.ndarray, dp: list[float]) -> np.ndarray:
    out = X.copy()
    out[:3, 3] += dp
    return out


def run_core(report: Callable[[str], object] = print) -> MotionBenchmark:
    """Measure the planner and report one line per figure through ``report``."""
    kinematics = Kinematics()
    planner = MotionPlanner(kinematics)
    X0 = kinematics.forward_kinematics(Q_START)
    q_goal = np.array([1.0, -0.8, 0.5, -0.4, 1.2, 0.5])
    X_goal = kinematics.forward_kinematics(q_goal)

    inp = planner.ptp_input(Q_START, q_goal)
    otg, traj = Ruckig(6), Trajectory(6)
    if otg.calculate(inp, traj) != Result.Working:
        raise RuntimeError("ruckig baseline failed")
    ruckig_us = _best_ms(lambda: otg.calculate(inp, traj), 2000) * 1e3

    ptp = [MotionSegment.ptp(q_goal)]
    ptp_pose = [MotionSegment.ptp(X_BT=X_goal)]
    lin = [MotionSegment.lin(_shifted(X0, [0.3, 0.4, 0.0]))]
    circ = [MotionSegment.circ(X0[:3, 3] + [0.16, 0.16, 0.0], _shifted(X0, [0.0, 0.32, 0.0]))]
    side = 0.2
    program = [MotionSegment.ptp(Q_START + [0.2, 0.1, -0.1, 0.1, 0.1, 0.2], blend_radius=0.05)]
    X1 = kinematics.forward_kinematics(Q_START + [0.2, 0.1, -0.1, 0.1, 0.1, 0.2])
    for dp in ([side, 0, 0], [side, side, 0], [0, side, 0], [0, 0, 0]):
        program.append(MotionSegment.lin(_shifted(X1, dp), blend_radius=0.05))
    program.append(MotionSegment.circ(X1[:3, 3] + [-0.1, -0.1, 0.0], _shifted(X1, [0, -0.2, 0]),
                                      blend_radius=0.03))
    program.append(MotionSegment.ptp(Q_START))

    plans = {name: planner.plan(segments, Q_START)
             for name, segments in (("lin", lin), ("circ", circ), ("program", program))}
    result = MotionBenchmark(
        ruckig_calculate_us=ruckig_us,
        ptp_ms=_best_ms(lambda: planner.plan(ptp, Q_START), 200),
        ptp_pose_ms=_best_ms(lambda: planner.plan(ptp_pose, Q_START), 100),
        lin_ms=_best_ms(lambda: planner.plan(lin, Q_START), 10),
        circ_ms=_best_ms(lambda: planner.plan(circ, Q_START), 10),
        program_ms=_best_ms(lambda: planner.plan(program, Q_START), 3),
        program_segments=len(program),
        lin_duration=plans["lin"].duration, circ_duration=plans["circ"].duration,
        program_duration=plans["program"].duration)
    verdict = {True: "PASS", False: "FAIL"}
    passed = result.passed
    circ_length = plans["circ"].segments[0].path_length
    program_per_segment = result.program_ms / result.program_segments
    rows = [
        ("ruckig calculate (6 DoF, baseline)", f"{result.ruckig_calculate_us:8.2f} us", ""),
        ("PTP (joint target)", f"{result.ptp_ms:8.3f} ms",
         f"target <= {PTP_TARGET_MS:g} ms  {verdict[passed['ptp']]}"),
        ("PTP (pose target, with IK)", f"{result.ptp_pose_ms:8.3f} ms", ""),
        (f"LIN 0.5 m ({result.lin_duration:.3f} s of motion)", f"{result.lin_ms:8.3f} ms",
         f"target <= {LIN_TARGET_MS:g} ms  {verdict[passed['lin']]}"),
        (f"CIRC {circ_length:.3f} m ({result.circ_duration:.3f} s of motion)",
         f"{result.circ_ms:8.3f} ms", f"target <= {CIRC_TARGET_MS:g} ms  "
                                      f"{verdict[passed['circ']]}"),
        (f"blended program ({result.program_segments} segments, "
         f"{result.program_duration:.3f} s)", f"{result.program_ms:8.3f} ms",
         f"{program_per_segment:.2f} ms/segment, target <= "
         f"{PROGRAM_TARGET_MS_PER_SEGMENT:g}  {verdict[passed['program']]}"),
    ]
    for label, value, verdict_text in rows:
        report(f"{label:<44}{value}  {verdict_text}".rstrip())
    return result


if __name__ == "__main__":
    run_core()
