"""``./kr6 bench recorder``: the MCAP recorder under the issue's load, with a baseline.

In one run, on a private domain, each phase ``--duration`` s: (1) the load publisher
alone (1 kHz ``/joint_states``, 250 Hz ``/kr6/joint_setpoint``, latched
``/robot_description``); (2) the same load received by a bare subscriber that drops
every message (the DDS floor of receiving it, ``bare_subscriber.py``); (3) the load
recorded by ``kr6_record`` (which also writes ``/tf`` at 100 Hz from the joint states),
stopped with SIGINT. Prints the CPU of each process (from ``/proc``: user + system time
of all threads over the measured window) and the ratios, messages sent/recorded/dropped
per topic, and whether the bag reads back whole with the ``mcap`` reader (CRC checks
on) and with ``rosbags``.

Targets: zero drops; recording adds <= 10 % CPU (of one core) to the stack.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from kr6_bringup_scripts import bag_tools
from kr6_bringup_scripts.bag_writer import summary_path
from kr6_bringup_scripts.domain import lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from ros_bench import verdict

ROOT = Path(__file__).resolve().parents[1]
PUBLISHER = ROOT / "kr6_bringup_scripts" / "test" / "_publisher_helper.py"
BARE_SUBSCRIBER = Path(__file__).with_name("bare_subscriber.py")
SETPOINT_HZ = 250.0
STREAMS = ("/joint_states", "/kr6/joint_setpoint")
CPU_TARGET = 0.10
SETTLE_S = 2.0
READY_TIMEOUT_S = 30.0
EXIT_TIMEOUT_S = 30.0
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


def publisher(env: dict, log_dir: Path, report: Path, duration_s: float) -> NodeProcess:
    return NodeProcess.start("publisher", [
        sys.executable, str(PUBLISHER), "--report", str(report), "--duration",
        str(duration_s), "--setpoint-hz", str(SETPOINT_HZ)], env, log_dir)


def wait_for_log(proc: NodeProcess, texts: tuple[str, ...], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        log = proc.log_path.read_text(errors="replace") if proc.log_path.exists() else ""
        if all(t in log for t in texts):
            return
        if not proc.alive():
            break
        time.sleep(0.05)
    raise RuntimeError(f"{proc.name}: {texts} not logged in {timeout_s} s:\n{proc.tail(30)}")


def wait_exit(proc: NodeProcess, timeout_s: float) -> int:
    assert proc.popen is not None
    return proc.popen.wait(timeout=timeout_s)


def read_back(bag: Path, workdir: Path) -> tuple[int, int]:
    """Messages read by the mcap reader (CRCs validated) and decoded by rosbags."""
    with open(bag, "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        n_mcap = sum(1 for _ in reader.iter_messages())
    copy_dir = workdir / "rosbags"
    copy_dir.mkdir()
    shutil.copy(bag, copy_dir / bag.name)
    bag_tools.reindex(copy_dir)
    with AnyReader([copy_dir]) as reader:
        n_rosbags = sum(1 for c, _t, raw in reader.messages()
                        if reader.deserialize(raw, c.msgtype) is not None)
    return n_mcap, n_rosbags


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="measured seconds per phase")
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="kr6-bench-record-"))
    logs = workdir / "logs"
    publish_s = args.duration + 2 * SETTLE_S
    with lease_domain() as lease:
        base = publisher(lease.env, logs, workdir / "baseline.json", publish_s)
        try:
            time.sleep(SETTLE_S)
            baseline = measure_cpu({"publisher": base}, args.duration)
            wait_exit(base, EXIT_TIMEOUT_S)
        finally:
            base.stop()

        bare = NodeProcess.start("bare_subscriber", [sys.executable, str(BARE_SUBSCRIBER),
                                                     *STREAMS], lease.env, logs)
        floor_pub = None
        try:
            wait_for_log(bare, ("subscribed",), READY_TIMEOUT_S)
            floor_pub = publisher(lease.env, logs, workdir / "floor.json", publish_s)
            time.sleep(SETTLE_S)
            floor = measure_cpu({"publisher": floor_pub, "subscriber": bare}, args.duration)
            wait_exit(floor_pub, EXIT_TIMEOUT_S)
        finally:
            for proc in (floor_pub, bare):
                if proc is not None:
                    proc.stop()

        bag = workdir / "load.mcap"
        recorder = NodeProcess.start("kr6_record", node_command("kr6_record", args=[str(bag)]),
                                     lease.env, logs)
        load = None
        try:
            wait_for_log(recorder, ("recording to",), READY_TIMEOUT_S)
            load = publisher(lease.env, logs, workdir / "sent.json", publish_s)
            wait_for_log(recorder, tuple(f"recording {t}" for t in STREAMS), READY_TIMEOUT_S)
            time.sleep(SETTLE_S)
            loaded = measure_cpu({"publisher": load, "recorder": recorder}, args.duration)
            wait_exit(load, EXIT_TIMEOUT_S)
            time.sleep(0.5)
            recorder.popen.send_signal(signal.SIGINT)
            rc = wait_exit(recorder, EXIT_TIMEOUT_S)
        finally:
            for proc in (load, recorder):
                if proc is not None:
                    proc.stop()

    sent = json.loads((workdir / "sent.json").read_text())
    summary = json.loads(summary_path(bag).read_text())
    n_mcap, n_rosbags = read_back(bag, workdir)
    stack = baseline.share("publisher")
    rec = loaded.share("recorder")
    print(f"baseline: load publisher alone      {stack * 100:6.1f} % of a core "
          f"({baseline.wall_s:.1f} s)")
    bare = floor.share("subscriber")
    print(f"bare subscriber: load publisher      {floor.share('publisher') * 100:6.1f} % "
          f"of a core (delivering to one subscriber)")
    print(f"bare subscriber: take and drop       {bare * 100:6.1f} % of a core "
          f"(the DDS floor of receiving this load)")
    print(f"recording: load publisher            {loaded.share('publisher') * 100:6.1f} % "
          f"of a core")
    print(f"recording: kr6_record                {rec * 100:6.1f} % of a core "
          f"({rec / 2 * 100:.1f} % of this 2-core machine; {rec / bare:.2f}x the bare "
          f"subscriber)")
    drops = 0
    for topic in STREAMS:
        t = summary["topics"][topic]
        drops += t["drops"]
        print(f"  {topic:<22} sent {sent[topic]['count']:>7}  recorded {t['count']:>7}  "
              f"drops {t['drops']}  stamp gaps {t['stamp_gaps']}")
    print("  (sent - recorded: published before the recorder had discovered the topic, "
          "as with any late joiner of a volatile topic)")
    for topic in ("/tf", "/tf_static", "/robot_description"):
        count = summary["topics"].get(topic, {}).get("count", 0)
        print(f"  {topic:<22} recorded {count:>7}")
    total = summary["message_count"]
    print(f"read back: mcap (CRC checked) {n_mcap}, rosbags {n_rosbags} of {total} messages; "
          f"recorder exit code {rc}")
    whole = n_mcap == n_rosbags == total and rc == 0
    print(f"zero drops at 1 kHz + 250 Hz + 100 Hz /tf: {verdict(drops == 0)}")
    print(f"recording adds {rec * 100:.1f} % CPU (target <= {CPU_TARGET * 100:.0f} % of a "
          f"core): {verdict(rec <= CPU_TARGET)}")
    print(f"bag reads back whole in two readers: {verdict(whole)}")
    shutil.rmtree(workdir, ignore_errors=True)
    return 0 if drops == 0 and whole else 1


if __name__ == "__main__":
    sys.exit(main())
