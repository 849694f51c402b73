"""``./kr6 bench recorder``: the MCAP recorder under the issue's load, with baselines.

In one run, on a private domain, each phase ``--duration`` s, on a synthetic load (1 kHz
``/joint_states``, 250 Hz ``/kr6/joint_setpoint``, latched ``/robot_description``):
the load publisher alone; the load into a bare subscriber that drops every message (the
DDS floor of receiving it, ``bare_subscriber.py``); the load recorded by ``kr6_record``,
stopped with SIGINT, in its default mode (reliable where the publishers are, as rosbag2)
and with ``--best-effort``.
Prints the CPU of each process (from ``/proc``: user + system time of all threads over
the measured window), what recording adds, messages sent/recorded/dropped per topic, and
whether each bag reads back whole with the ``mcap`` reader (CRC checks on) and with
``rosbags``. Then the real stack (``--stack-seconds`` per run): sim_robot publishing
/joint_states at 1 kHz, motion_server streaming the windows of a continuous program
to the joint_trajectory_controller, kinematics_server, dynamics_server, robot_state_publisher -- without and
with ``kr6_record`` in both modes.

Targets: zero drops; recording adds <= 10 % CPU (of one core) to the stack.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.bag.metadata import summary_path
from kr6_bringup_scripts.domain import lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from ros_bench import CpuWindow, measure_cpu, verdict

ROOT = Path(__file__).resolve().parents[1]
PUBLISHER = ROOT / "kr6_bringup_scripts" / "test" / "_publisher_helper.py"
BARE_SUBSCRIBER = Path(__file__).with_name("bare_subscriber.py")
SETPOINT_HZ = 250.0
STREAMS = ("/joint_states", "/kr6/joint_setpoint")
CPU_TARGET = 0.10
SETTLE_S = 2.0
READY_TIMEOUT_S = 30.0
EXIT_TIMEOUT_S = 30.0
def publisher(env: dict, log_dir: Path, report: Path, duration_s: float) -> NodeProcess:
    return NodeProcess.start("publisher", [
        sys.executable, str(PUBLISHER), "--report", str(report), "--duration",
        str(duration_s), "--setpoint-hz", str(SETPOINT_HZ)], env, log_dir)


def read_back(bag: Path, workdir: Path) -> tuple[int, int]:
    """Messages read by the mcap reader (CRCs validated) and decoded by rosbags."""
    with open(bag, "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        n_mcap = sum(1 for _ in reader.iter_messages())
    copy_dir = workdir / "rosbags"
    copy_dir.mkdir(parents=True)
    shutil.copy(bag, copy_dir / bag.name)
    bag_tools.reindex(copy_dir)
    with AnyReader([copy_dir]) as reader:
        n_rosbags = sum(1 for c, _t, raw in reader.messages()
                        if reader.deserialize(raw, c.msgtype) is not None)
    return n_mcap, n_rosbags


STACK = ("robot_state_publisher", "kinematics_server", "dynamics_server", "sim_robot",
         "motion_server")
STACK_JOINT_STATES_HZ = 1000.0
#: Recorder modes compared: the default (reliable where the publishers are, as rosbag2)
#: and --best-effort (publishers pay no acknowledgements).
MODES = (("default", []), ("--best-effort", ["--best-effort"]))


def start_recorder(bag: Path, extra: list[str], env: dict, logs: Path) -> NodeProcess:
    return NodeProcess.start("kr6_record", node_command("kr6_record", args=[str(bag), *extra]),
                             env, logs)


def stop_recorder(recorder: NodeProcess) -> int:
    """SIGINT (the bag is closed with its summary); the exit code."""
    assert recorder.popen is not None
    recorder.popen.send_signal(signal.SIGINT)
    return recorder.wait_exit(EXIT_TIMEOUT_S)


@dataclass
class Recording:
    """One recorder run on the synthetic load."""

    mode: str
    cpu: CpuWindow
    sent: dict
    summary: dict
    rc: int
    bag: Path


def record_load(mode: str, extra: list[str], env: dict, workdir: Path, duration: float,
                publish_s: float) -> Recording:
    bag = workdir / f"load-{mode.lstrip('-')}.mcap"
    recorder = start_recorder(bag, extra, env, workdir / "logs")
    load = None
    try:
        recorder.wait_for_log("recording to", timeout_s=READY_TIMEOUT_S)
        sent_file = bag.with_suffix(".sent.json")
        load = publisher(env, workdir / "logs", sent_file, publish_s)
        recorder.wait_for_log(*(f"recording {t}" for t in STREAMS),
                              timeout_s=READY_TIMEOUT_S)
        time.sleep(SETTLE_S)
        cpu = measure_cpu({"publisher": load, "recorder": recorder}, duration)
        load.wait_exit(EXIT_TIMEOUT_S)
        time.sleep(0.5)
        rc = stop_recorder(recorder)
    finally:
        for proc in (load, recorder):
            if proc is not None:
                proc.stop()
    return Recording(mode, cpu, json.loads(sent_file.read_text()),
                     json.loads(summary_path(bag).read_text()), rc, bag)


def stack_phase(session: Any, procs: dict[str, NodeProcess], q0: Any, seconds: float,
                bag: Path | None, extra: list[str]) -> tuple[CpuWindow, dict | None]:
    """Run a continuous motion program; measure the CPU of ``procs`` (and of a recorder
    writing ``bag`` if given) over ``seconds`` in its middle."""
    from rclpy.action import ActionClient

    from kr6_description.ros import names
    from kr6_description.ros.client import spin_until
    from kr6_interfaces.action import ExecuteMotion
    from ros_bench import swing_program

    measured = dict(procs)
    recorder = None
    if bag is not None:
        recorder = start_recorder(bag, extra, session.env, session.log_dir)
        session.processes.append(recorder)
        recorder.wait_for_log("recording /joint_states",
                              f"recording /{names.JTC_JOINT_TRAJECTORY}",
                              timeout_s=READY_TIMEOUT_S)
        measured["kr6_record"] = recorder
    client = ActionClient(session.node, ExecuteMotion, names.EXECUTE_MOTION)
    spin_until(session.executor, client.server_is_ready, READY_TIMEOUT_S)
    sent = client.send_goal_async(ExecuteMotion.Goal(
        segments=swing_program(q0, seconds + 2 * SETTLE_S)))
    spin_until(session.executor, sent.done, READY_TIMEOUT_S)
    spin_until(session.executor, lambda: False, SETTLE_S)
    window = measure_cpu(measured, seconds)
    result = sent.result().get_result_async()
    spin_until(session.executor, result.done, seconds + 60.0)
    client.destroy()
    summary = None
    if recorder is not None:
        stop_recorder(recorder)
        session.processes.remove(recorder)
        summary = json.loads(summary_path(bag).read_text())
    return window, summary


def run_stack(seconds: float, workdir: Path) -> bool:
    """The real stack without and with the recorder; prints the figures, True if no drops."""
    import numpy as np
    from sensor_msgs.msg import JointState

    from kr6_description.ros import names, qos
    from kr6_description.ros.client import spin_until
    from ros_bench import bench_session

    print(f"\n== the real stack, {seconds:.0f} s of continuous motion per run (sim_robot "
          f"publishing /joint_states at {STACK_JOINT_STATES_HZ:.0f} Hz) ==")
    ok = True
    with bench_session() as session:
        procs = {n: session.start(n, ["-p", f"publish_rate:={STACK_JOINT_STATES_HZ}"]
                                       if n == "sim_robot" else None) for n in STACK}
        states: list = []
        sub = session.node.create_subscription(JointState, names.JOINT_STATES, states.append,
                                               qos.STATE)
        if not spin_until(session.executor, lambda: bool(states), READY_TIMEOUT_S):
            raise RuntimeError("the stack did not come up")
        q0 = np.array(states[-1].position)
        session.node.destroy_subscription(sub)
        bare, _ = stack_phase(session, procs, q0, seconds, None, [])
        stack_alone = sum(bare.share(n) for n in procs)
        print(f"stack without recording: {stack_alone * 100:6.1f} % of a core "
              f"({', '.join(f'{n} {bare.share(n) * 100:.1f}' for n in procs)})")
        for mode, extra in MODES:
            loaded, summary = stack_phase(session, procs, q0, seconds,
                                          workdir / f"stack-{mode.lstrip('-')}.mcap", extra)
            assert summary is not None
            stack_loaded = sum(loaded.share(n) for n in procs)
            rec = loaded.share("kr6_record")
            added = stack_loaded + rec - stack_alone
            counts = ", ".join(f"{t} {summary['topics'].get(t, {}).get('count', 0)}"
                               for t in ("/joint_states", f"/{names.JTC_JOINT_TRAJECTORY}",
                                         "/tf"))
            print(f"recording ({mode:<13}): stack {stack_loaded * 100:6.1f} %, kr6_record "
                  f"{rec * 100:4.1f} %: adds {added * 100:5.1f} % of a core in total "
                  f"({added / stack_alone * 100:5.1f} % of the stack's own CPU); "
                  f"drops {summary['drops']} ({counts})")
            for topic, t in summary["topics"].items():
                if t["drops"]:
                    print(f"    {topic}: {t['drops']} dropped of {t['count']}")
            ok = ok and summary["drops"] == 0
    print("  (the stack's CPU varies by several % of a core between runs on this host; "
          "the synthetic load above is the controlled measurement)")
    print(f"zero drops on the real stack: {verdict(ok)}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="measured seconds per phase of the synthetic load (0: skip)")
    parser.add_argument("--stack-seconds", type=float, default=60.0,
                        help="measured seconds per run on the real stack (0: skip)")
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="kr6-bench-record-"))
    logs = workdir / "logs"
    publish_s = args.duration + 2 * SETTLE_S
    if args.duration <= 0:
        ok = run_stack(args.stack_seconds, workdir)
        shutil.rmtree(workdir, ignore_errors=True)
        return 0 if ok else 1
    with lease_domain() as lease:
        base = publisher(lease.env, logs, workdir / "baseline.json", publish_s)
        try:
            time.sleep(SETTLE_S)
            baseline = measure_cpu({"publisher": base}, args.duration)
            base.wait_exit(EXIT_TIMEOUT_S)
        finally:
            base.stop()

        bare = NodeProcess.start("bare_subscriber", [sys.executable, str(BARE_SUBSCRIBER),
                                                     *STREAMS], lease.env, logs)
        floor_pub = None
        try:
            bare.wait_for_log("subscribed", timeout_s=READY_TIMEOUT_S)
            floor_pub = publisher(lease.env, logs, workdir / "floor.json", publish_s)
            time.sleep(SETTLE_S)
            floor = measure_cpu({"publisher": floor_pub, "subscriber": bare}, args.duration)
            floor_pub.wait_exit(EXIT_TIMEOUT_S)
        finally:
            for proc in (floor_pub, bare):
                if proc is not None:
                    proc.stop()
        recordings = [record_load(mode, extra, lease.env, workdir, args.duration, publish_s)
                      for mode, extra in MODES]

    alone = baseline.share("publisher")
    print(f"load publisher alone                 {alone * 100:6.1f} % of a core "
          f"({baseline.wall_s:.1f} s per phase)")
    print(f"bare subscriber (take and drop)      {floor.share('subscriber') * 100:6.1f} % of a "
          f"core; the publisher then {floor.share('publisher') * 100:.1f} %")
    ok = True
    for r in recordings:
        rec, pub = r.cpu.share("recorder"), r.cpu.share("publisher")
        added = rec + pub - alone
        drops = sum(r.summary["topics"][t]["drops"] for t in STREAMS)
        n_mcap, n_rosbags = read_back(r.bag, workdir / r.bag.stem)
        total = r.summary["message_count"]
        whole = n_mcap == n_rosbags == total and r.rc == 0
        print(f"\nkr6_record {r.mode}: {rec * 100:.1f} % of a core ({rec / 2 * 100:.1f} % of "
              f"this 2-core machine); the publisher {pub * 100:.1f} %: recording adds "
              f"{added * 100:.1f} % of a core to publisher + recorder")
        for topic in STREAMS:
            t = r.summary["topics"][topic]
            print(f"  {topic:<22} sent {r.sent[topic]['count']:>7}  recorded {t['count']:>7}  "
                  f"drops {t['drops']}  stamp gaps {t['stamp_gaps']}")
        latched = r.summary["topics"].get("/robot_description", {}).get("count", 0)
        print(f"  /robot_description (latched) {latched} recorded")
        print(f"  read back: mcap (CRC checked) {n_mcap}, rosbags {n_rosbags} of {total} "
              f"messages; exit code {r.rc}")
        print(f"  zero drops at 1 kHz + 250 Hz: {verdict(drops == 0)}; bag whole "
              f"in two readers: {verdict(whole)}")
        print(f"  kr6_record's own CPU <= {CPU_TARGET * 100:.0f} % of a core: "
              f"{verdict(rec <= CPU_TARGET)}; all it adds (its own + the publisher's "
              f"deliveries) <= {CPU_TARGET * 100:.0f} %: {verdict(added <= CPU_TARGET)}")
        ok = ok and drops == 0 and whole
    stack_ok = run_stack(args.stack_seconds, workdir) if args.stack_seconds > 0 else True
    shutil.rmtree(workdir, ignore_errors=True)
    return 0 if ok and stack_ok else 1


if __name__ == "__main__":
    sys.exit(main())
