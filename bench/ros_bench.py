"""Shared parts of the ROS benchmarks: a private domain, server processes, latency stats."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from kr6_bringup_scripts.processes import NodeProcess
from kr6_bringup_scripts.session import StackSession

WARMUP_CALLS = 50
SERVER_TIMEOUT_S = 20.0

CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, all threads (s)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
        fields = stat.read().rsplit(") ", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


@dataclass
class CpuWindow:
    """CPU used by some processes between two instants, as a fraction of one core."""

    wall_s: float
    cpu_s: dict[str, float]

    def share(self, name: str) -> float:
        return self.cpu_s[name] / self.wall_s


def measure_cpu(procs: dict[str, NodeProcess], window_s: float) -> CpuWindow:
    """Sleep ``window_s`` and return the CPU each process used meanwhile."""
    before = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    t0 = time.monotonic()
    time.sleep(window_s)
    after = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    return CpuWindow(time.monotonic() - t0, {n: after[n] - before[n] for n in procs})


@dataclass(frozen=True)
class Latency:
    """Round-trip latencies of sequential calls (s)."""

    samples: np.ndarray

    @property
    def p50(self) -> float:
        return float(np.percentile(self.samples, 50))

    @property
    def p99(self) -> float:
        return float(np.percentile(self.samples, 99))

    def line(self, label: str) -> str:
        return (f"{label:<34} p50 {self.p50 * 1e3:7.3f} ms   p99 {self.p99 * 1e3:7.3f} ms   "
                f"({len(self.samples)} calls, {len(self.samples) / self.samples.sum():.0f}/s)")


class BenchSession(StackSession):
    """A benchmark's private stack (:class:`StackSession`) and its helper scripts."""

    def start_script(self, name: str, args: list[str] | None = None) -> NodeProcess:
        """Run ``bench/<name>.py`` (a helper of the benchmarks) as a process."""
        script = Path(__file__).with_name(f"{name}.py")
        return self.start_command(name, [sys.executable, str(script), *(args or [])])

    def latency(self, srv_type: Any, srv_name: str, request: Any, calls: int) -> Latency:
        """``calls`` sequential calls (after a warm-up), each waited for by spin_once."""
        client = self.node.create_client(srv_type, srv_name)
        if not client.wait_for_service(timeout_sec=SERVER_TIMEOUT_S):
            raise RuntimeError(f"{srv_name} not available")
        for _ in range(WARMUP_CALLS):
            self.call(client, request, 2.0)
        samples = np.empty(calls)
        for k in range(calls):
            t0 = time.perf_counter()
            future = client.call_async(request)
            while not future.done():
                self.executor.spin_once(timeout_sec=1.0)
            samples[k] = time.perf_counter() - t0
        self.node.destroy_client(client)
        return Latency(samples)


@contextmanager
def bench_session() -> Iterator[BenchSession]:
    """Lease a domain, init rclpy on it; stop every started process at the end."""
    log_dir = Path(tempfile.mkdtemp(prefix="kr6-bench-"))
    with BenchSession("kr6_bench_client", log_dir) as session:
        yield session


#: Joint offsets (rad) of the benchmarks' back-and-forth PTP program.
SWING = (0.6, -0.3, 0.3, 0.5, 0.4, 0.8)


def swing_program(q0: np.ndarray, seconds: float) -> list:
    """PTPs from q0 to q0 + SWING and back with fine stops, about ``seconds`` long (the
    setpoint stream never pauses: each segment starts where the last one stopped)."""
    from kr6_interfaces.msg import MotionSegment
    from kr6_kinematics.kinematics import Kinematics
    from kr6_kinematics.motion import MotionPlanner
    swing = np.array(SWING)
    segment_s = MotionPlanner(Kinematics()).ptp_duration(q0, q0 + swing, velocity_scaling=0.5,
                                                         acceleration_scaling=0.5)
    segments = []
    while len(segments) * segment_s < seconds:
        target = q0 + swing if len(segments) % 2 == 0 else q0
        segments.append(MotionSegment(type=MotionSegment.PTP, joint_target=target.tolist(),
                                      velocity_scaling=0.5, acceleration_scaling=0.5))
    return segments


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"
