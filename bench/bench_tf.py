"""``./kr6 bench tf``: robot_state_publisher on sim_robot's /joint_states, with a baseline.

In one run, on a private domain, each phase ``--duration`` s (60 by default):

1. sim_robot (real time, /joint_states at 250 Hz) and a bare subscriber that takes
   every message as bytes and does nothing with it (``bare_subscriber.py --threaded``:
   the same subscription, thread and wake-ups as robot_state_publisher's): the floor of
   receiving the stream;
2. sim_robot and robot_state_publisher (every /joint_states message -> one /tf);
3. the same with sim_robot's ``fast`` clock (as fast as it can, /joint_states in
   bursts).

In every phase this process takes /joint_states and /tf as bytes and matches them by
stamp: every /joint_states message received in the window must have its /tf (same
stamp; 0 missing). CPU of each process over the window from ``/proc`` (user + system,
all threads), as a fraction of one core.

Targets: 0 /tf missing at 250 Hz and in fast mode; robot_state_publisher at 250 Hz
<= 2 % of a core (the stack idle must stay <= 8 % in all, sim_robot alone ~5-6 %).
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_bringup_scripts.processes import NodeProcess
from kr6_description.ros import names
from ros_bench import BenchSession, bench_session, cpu_seconds, verdict

READY_TIMEOUT_S = 30.0
SETTLE_S = 2.0
#: /tf of the window's last joint states may arrive this much later.
TAIL_S = 1.0
POLL_S = 0.01
RSP_CPU_TARGET = 0.02
#: Deep enough for 1 s of the fast sim's bursts between two polls of this process.
COUNTER_QOS = QoSProfile(depth=20000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
_STAMP = struct.Struct("<iI")
#: sim_robot's /joint_states period in simulated time (250 Hz), in both clocks.
SIM_PERIOD_NS = 4_000_000


def _stamp(data: bytes, offset: int) -> int:
    sec, nanosec = _STAMP.unpack_from(data, offset)
    return sec * 1_000_000_000 + nanosec


@dataclass
class Phase:
    """One measured window: CPU share per process, messages matched by stamp."""

    name: str
    wall_s: float
    cpu: dict[str, float]
    joint_states: int
    tf: int
    missing: int
    extra: int
    js_gaps: int
    tf_gaps: int

    def share(self, process: str) -> float:
        return self.cpu[process] / self.wall_s


class Counter:
    """/joint_states and /tf of this process's node, taken raw: (receive time, stamp)."""

    def __init__(self, session: BenchSession) -> None:
        node = session.node
        self._subs = {
            names.JOINT_STATES: node.create_subscription(JointState, names.JOINT_STATES,
                                                         lambda _m: None, COUNTER_QOS,
                                                         raw=True),
            names.TF: node.create_subscription(TFMessage, names.TF, lambda _m: None,
                                               COUNTER_QOS, raw=True)}
        # stamp of a JointState: its header (after the 4-byte CDR header); of a
        # TFMessage: its first transform's header (after the sequence length)
        self._offsets = {names.JOINT_STATES: 4, names.TF: 8}
        self.seen: dict[str, list[tuple[float, int]]] = {t: [] for t in self._subs}
        self._node = node

    def poll(self) -> None:
        now = time.monotonic()
        for topic, sub in self._subs.items():
            seen, offset = self.seen[topic], self._offsets[topic]
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    seen.append((now, _stamp(taken[0], offset)))

    def run_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            time.sleep(POLL_S)
            self.poll()

    def close(self) -> None:
        for sub in self._subs.values():
            self._node.destroy_subscription(sub)


def measure(session: BenchSession, name: str, procs: dict[str, NodeProcess],
            duration: float, with_tf: bool) -> Phase:
    counter = Counter(session)
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not (counter.seen[names.JOINT_STATES] and
                   (counter.seen[names.TF] or not with_tf)):
            if time.monotonic() > deadline or not all(p.alive() for p in procs.values()):
                raise RuntimeError(f"{name}: no data within {READY_TIMEOUT_S} s\n" +
                                   "\n".join(p.tail() for p in procs.values()))
            counter.run_for(0.1)
        counter.run_for(SETTLE_S)
        before = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        t0 = time.monotonic()
        counter.run_for(duration)
        t1 = time.monotonic()
        after = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        counter.run_for(TAIL_S)
    finally:
        counter.close()
    js = counter.seen[names.JOINT_STATES]
    tf = counter.seen[names.TF]
    js_window = [s for t, s in js if t0 <= t <= t1]
    tf_all, js_all = {s for _t, s in tf}, {s for _t, s in js}
    tf_window = [s for t, s in tf if t0 <= t <= t1]
    return Phase(name, t1 - t0, {n: after[n] - before[n] for n in procs}, len(js_window),
                 len(tf_window), sum(s not in tf_all for s in js_window) if with_tf else 0,
                 sum(s not in js_all for s in tf_window), _gaps(js_all), _gaps(tf_all))


def _gaps(stamps: set[int]) -> int:
    """Messages missing from a stream of sim_robot stamps (one per SIM_PERIOD_NS)."""
    ordered = sorted(stamps)
    return sum(max(0, round((b - a) / SIM_PERIOD_NS) - 1) for a, b in zip(ordered, ordered[1:]))


def run_phase(session: BenchSession, name: str, sim_args: list[str], duration: float,
              bare: bool) -> Phase:
    sim = session.start("sim_robot", sim_args)
    second = (session.start_script("bare_subscriber", ["--threaded", names.JOINT_STATES])
              if bare else session.start("robot_state_publisher"))
    label = "bare_subscriber" if bare else "robot_state_publisher"
    try:
        return measure(session, name, {"sim_robot": sim, label: second}, duration,
                       with_tf=not bare)
    finally:
        for proc in (second, sim):
            proc.stop()
            session.processes.remove(proc)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="measured seconds per phase")
    args = parser.parse_args()
    print(f"== robot_state_publisher on sim_robot's /joint_states, {args.duration:.0f} s "
          f"per phase ==", flush=True)
    with bench_session() as session:
        floor = run_phase(session, "sim_robot + bare subscriber", [], args.duration, True)
        real = run_phase(session, "sim_robot + robot_state_publisher", [], args.duration,
                         False)
        fast = run_phase(session, "fast sim_robot + robot_state_publisher",
                         ["-p", "clock:=fast"], args.duration, False)
    bare, rsp = floor.share("bare_subscriber"), real.share("robot_state_publisher")
    print(f"sim_robot real time + bare subscriber:           sim_robot "
          f"{floor.share('sim_robot') * 100:5.1f} %, bare subscriber {bare * 100:4.1f} % "
          f"of a core ({floor.joint_states / floor.wall_s:.0f} /joint_states per s)")
    print(f"sim_robot real time + robot_state_publisher:      sim_robot "
          f"{real.share('sim_robot') * 100:5.1f} %, robot_state_publisher {rsp * 100:4.1f} % "
          f"(the bare subscriber's {bare * 100:.1f} % + {(rsp - bare) * 100:.1f} % for "
          f"computing and publishing /tf; {rsp / max(bare, 1e-9):.1f}x the floor)")
    for phase in (real, fast):
        print(f"  {phase.name}: /joint_states {phase.joint_states} "
              f"({phase.joint_states / phase.wall_s:.0f} per s), /tf {phase.tf}; "
              f"/joint_states without their /tf: {phase.missing}, /tf without a "
              f"/joint_states: {phase.extra}; robot_state_publisher "
              f"{phase.share('robot_state_publisher') * 100:.1f} % of a core")
        print(f"    gaps in the stamps received here: /joint_states {phase.js_gaps} (lost on "
              f"the way to this process), /tf {phase.tf_gaps} (lost on the way to or from "
              f"robot_state_publisher)")
    ok_real = real.missing == 0 and real.joint_states > 0
    ok_fast = fast.missing == 0 and fast.joint_states > 0
    ok_cpu = rsp <= RSP_CPU_TARGET
    print(f"every /joint_states gets its /tf at 250 Hz (0 missing of {real.joint_states}): "
          f"{verdict(ok_real)}")
    print(f"every /joint_states gets its /tf in fast mode (0 missing of {fast.joint_states}): "
          f"{verdict(ok_fast)}")
    print(f"robot_state_publisher <= {RSP_CPU_TARGET * 100:.0f} % of a core at 250 Hz: "
          f"{verdict(ok_cpu)}")
    return 0 if ok_real and ok_fast and ok_cpu else 1


if __name__ == "__main__":
    sys.exit(main())
