"""``./kr6 bench memory``: motion_server's memory over a 5,000-segment program.

1. **Core, in this process** (no ROS graph): the program (``--segments`` PTPs back and
   forth, :data:`ros_bench.SWING` times ``--amplitude``, half speed) planned by
   ``MotionPlanner.plan``; its planned-trajectory message built as motion_server does
   (``conversions.trajectory_msg``) and, as the baseline, its CDR bytes built by
   ``conversions.trajectory_cdr``; the raw /joint_states a motion of that length keeps
   for its deviation (250 Hz) and their decoding at its end. For each: time, growth of
   the resident size, tracemalloc's peak of the Python allocations (``--trace`` only: it
   slows the message build 5x), and the resident size once everything is freed, before
   and after ``release_free_memory`` (gc + glibc ``malloc_trim``).
2. **motion_server** (with sim_robot, on a private domain): its resident size idle (after a
   :data:`WARMUP_SEGMENTS`-segment goal, once the action server dropped it; the size
   before any goal is printed too), the peak (VmHWM) while the program is planned and published and runs, and after the goal
   ended (canceled after ``--run-seconds``, or at its end with ``--full``), against the
   target: back within 20 MB of idle.
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from kr6_description.ros import names, qos
from kr6_description.ros.conversions import status_values, trajectory_cdr, trajectory_msg
from kr6_description.ros.memory import peak_rss_bytes, release_free_memory, rss_bytes
from kr6_interfaces.msg import MotionSegment as MotionSegmentMsg
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import MotionPlanner, MotionSegment
from kr6_system_tests.faults import result_of, send_goal, start_and_wait, subscribe_joint_states
from kr6_system_tests.harness import ros_test_session
from kr6_kinematics.motion_server import DROPPED_POLL_S, RESULT_TIMEOUT_S
from ros_bench import SWING, verdict

MB = 2**20
AFTER_TARGET_BYTES = 20 * MB
JOINT_STATES_HZ = 250.0
Q_START = np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0])
SAMPLE_PERIOD_S = 0.1
SETTLE_S = 3.0
#: Segments of the goal run before "idle" is measured (what a server that has worked
#: rests at: shared-library code pages faulted in, first-use caches filled).
WARMUP_SEGMENTS = 10


def program(q0: np.ndarray, segments: int, amplitude: float) -> list[MotionSegment]:
    """PTPs from q0 to q0 + amplitude * SWING and back, half speed, fine stops."""
    swing = amplitude * np.array(SWING)
    return [MotionSegment.ptp(joint_target=q0 + (swing if k % 2 == 0 else 0.0),
                              velocity_scaling=0.5, acceleration_scaling=0.5)
            for k in range(segments)]


def goal_msgs(q0: np.ndarray, segments: int, amplitude: float) -> list[MotionSegmentMsg]:
    """The ExecuteMotion goal's segments of :func:`program`."""
    return [MotionSegmentMsg(type=MotionSegmentMsg.PTP, joint_target=s.joint_target.tolist(),
                             velocity_scaling=0.5, acceleration_scaling=0.5)
            for s in program(q0, segments, amplitude)]


def measure(label: str, make: Callable[[], object], trace: bool, per: int,
            unit: str = "sample") -> object:
    """Run ``make``; print its time, RSS growth and (traced) Python peak; its result."""
    release_free_memory()
    before = rss_bytes()
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    out = make()
    seconds = time.perf_counter() - t0
    traced = ""
    if trace:
        _current, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        traced = f", tracemalloc peak {peak / MB:7.1f} MB ({peak / per:5.0f} B per {unit})"
    grown = rss_bytes() - before
    print(f"{label:<44} {seconds:7.2f} s, RSS +{grown / MB:7.1f} MB "
          f"({grown / per:5.0f} B per {unit}){traced}")
    return out


def bench_core(segments: int, amplitude: float, trace: bool) -> None:
    kin = Kinematics()
    planner = MotionPlanner(kin)
    joints = list(kin.model.joint_names)
    prog = program(Q_START, segments, amplitude)
    release_free_memory()
    idle = rss_bytes()
    print(f"== core: {segments} PTPs (amplitude {amplitude} x SWING), this process "
          f"{idle / MB:.0f} MB ==")
    plan = measure("MotionPlanner.plan", lambda: planner.plan(prog, Q_START), trace,
                   max(1, segments), "segment")
    n = len(plan.t)
    arrays = sum(x.nbytes for x in (plan.t, plan.q, plan.v, plan.a, plan.j,
                                    plan.segment_index, plan.blend))
    print(f"   {n} samples ({plan.duration:.0f} s of motion); the plan's arrays "
          f"{arrays / MB:.1f} MB ({arrays / n:.0f} B per sample)")
    args = (joints, 1.0, plan.t, plan.q, plan.v, plan.a, kin.model.base_frame)
    cdr = measure("planned trajectory: trajectory_cdr (bytes)", lambda: trajectory_cdr(*args),
                  False, n)
    message = measure("planned trajectory: trajectory_msg (message)",
                      lambda: trajectory_msg(*args), trace, n)
    serialized = measure("   serialize_message (what publish does)",
                         lambda: serialize_message(message), False, n)
    print(f"   serialized {len(serialized) / MB:.1f} MB ({len(serialized) / n:.0f} B per "
          f"sample; trajectory_cdr {len(cdr) / MB:.1f} MB): a latched publisher keeps this")
    del message, serialized, cdr
    states_n = int(plan.duration * JOINT_STATES_HZ)
    state = serialize_message(JointState(name=joints, position=[0.1] * 6, velocity=[0.2] * 6,
                                         effort=[0.3] * 6))
    raw = measure(f"{states_n} raw /joint_states kept (bytes)",
                  lambda: [bytes(state[:-1]) + state[-1:] for _ in range(states_n)],
                  False, n)
    decoded = measure("   decoded at the end for the deviation",
                      lambda: [deserialize_message(d, JointState) for d in raw], trace, n)
    del raw, decoded, plan, args
    gc.collect()
    freed = rss_bytes()
    release_free_memory()
    trimmed = rss_bytes()
    print(f"everything freed: RSS {freed / MB:.0f} MB (+{(freed - idle) / MB:.0f} MB over "
          f"idle); after release_free_memory {trimmed / MB:.0f} MB "
          f"(+{(trimmed - idle) / MB:.0f} MB)")


def bench_server(segments: int, amplitude: float, run_seconds: float, full: bool) -> None:
    mode = "to its end" if full else f"canceled after {run_seconds:.0f} s"
    print(f"\n== motion_server: a {segments}-segment ExecuteMotion goal, run {mode} ==")
    with ros_test_session(Path(tempfile.mkdtemp(prefix="kr6-bench-memory-")),
                          "kr6_bench_memory") as ros:
        log = subscribe_joint_states(ros)
        status: dict[str, str] = {}
        ros.node.create_subscription(
            DiagnosticArray, names.SIM_STATUS,
            lambda m: status.update(status_values(m)),
            qos.STATE)
        procs = start_and_wait(ros, ("sim_robot", "motion_server"), log)
        pid = procs["motion_server"].pid
        ros.spin_until(lambda: bool(status), 10.0)
        ros.spin_for(SETTLE_S)
        cold = rss_bytes(pid)
        q0 = np.array(log.q[-1])
        result_of(ros, send_goal(ros, goal_msgs(q0, WARMUP_SEGMENTS, amplitude)))
        ros.spin_for(RESULT_TIMEOUT_S + DROPPED_POLL_S + 2.0)
        idle = rss_bytes(pid)
        ran_out = int(status.get("trajectories_ran_out", 0))
        goal = goal_msgs(q0, segments, amplitude)
        t0 = time.monotonic()
        handle = send_goal(ros, goal)
        accepted = time.monotonic() - t0
        future = handle.get_result_async()
        canceled = False
        while not future.done():
            ros.spin_for(SAMPLE_PERIOD_S)
            if not full and not canceled and time.monotonic() - t0 >= run_seconds:
                handle.cancel_goal_async()
                canceled = True
        result = result_of(ros, handle)
        peak = peak_rss_bytes(pid)
        ros.spin_for(SETTLE_S)
        soon = rss_bytes(pid)
        ros.spin_for(RESULT_TIMEOUT_S + DROPPED_POLL_S + 2.0 - SETTLE_S)
        after = rss_bytes(pid)
        ran_out = int(status.get("trajectories_ran_out", 0)) - ran_out
    print(f"goal accepted after {accepted:.2f} s; result: {result.message[:90]}")
    print(f"trajectories that ran out on the controller meanwhile: {ran_out} (0 unless the "
          f"stream stalled)")
    print(f"motion_server RSS: cold {cold / MB:.0f} MB, idle after a {WARMUP_SEGMENTS}-segment "
          f"warm-up goal {idle / MB:.0f} MB (+{(idle - cold) / MB:.0f}: code pages and "
          f"first-use caches)")
    print(f"motion_server RSS: idle {idle / MB:.0f} MB, peak {peak / MB:.0f} MB "
          f"(+{(peak - idle) / MB:.0f}), {SETTLE_S:.0f} s after the goal ended "
          f"{soon / MB:.0f} MB (+{(soon - idle) / MB:.0f}); once the action server has "
          f"dropped the ended goal (result_timeout {RESULT_TIMEOUT_S:.0f} s) and "
          f"given its memory back "
          f"{after / MB:.0f} MB (+{(after - idle) / MB:.0f} MB; target <= +20 MB) "
          f"{verdict(after - idle <= AFTER_TARGET_BYTES)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=5000)
    parser.add_argument("--amplitude", type=float, default=0.05,
                        help="fraction of ros_bench.SWING (0.05: 0.18 s per PTP)")
    parser.add_argument("--run-seconds", type=float, default=15.0)
    parser.add_argument("--full", action="store_true", help="run the goal to its end")
    parser.add_argument("--trace", action="store_true", help="tracemalloc the core steps")
    parser.add_argument("--core-only", action="store_true")
    args = parser.parse_args()
    bench_core(args.segments, args.amplitude, args.trace)
    if not args.core_only:
        bench_server(args.segments, args.amplitude, args.run_seconds, args.full)


if __name__ == "__main__":
    main()
