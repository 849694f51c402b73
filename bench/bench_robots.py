"""``./kr6 bench robots``: the cost per robot, N whole stacks running the milling program.

For each N (default 1, 2, 4, 8) it brings up N robots, each the whole stack of ``./kr6
up`` (robot_state_publisher, kinematics_server, dynamics_server, sim_robot,
motion_server, foxglove_bridge) and a recorder, every robot on a ROS domain of its own
(until namespaced stacks share one), then:

* goal pose -> first motion: a goal pose to every robot at the same instant, the first
  window of its motion on ``joint_trajectory_controller/joint_trajectory`` at this
  client (p50 over the goals and robots, as ``bench_motion``);
* the thesis's milling program on every robot at the same time, and meanwhile: CPU of
  the whole machine (``/proc/stat``, of ``nproc`` x 100 %) and of the stacks' processes,
  each sim's real-time factor (simulated over wall time between the ``/kr6/sim/status``
  messages before and after the program, by their stamps), missed physics steps (steps
  run against simulated time), host stalls and worst step lag, the ``/joint_states``
  this client received per second of their stamps (a lost message lowers it), the path
  deviation each program reports and the recorder's drops.

N = 1, measured in the same run, is the baseline: per N the CPU per robot and the
latency are printed as ratios to it, and the verdict says whether N robots still hold
real time (issue 14's targets: every sim RTF 1.000 +- 0.005, no missed step,
``/joint_states`` within 1 % of 250 Hz, no recorder drop; host stalls caught up are
printed, not judged): the first N that
does not is where this machine stops holding real time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionClient
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from kr6_bringup_scripts.bag.cdr import header_stamp_ns
from kr6_bringup_scripts.bringup import STACK
from kr6_bringup_scripts.domain import DomainLease, lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from kr6_bringup_scripts.program_runner import program_goal
from kr6_description.ros import names, qos
from kr6_description.ros.client import ClientSession
from kr6_description.ros.conversions import pose_from_matrix, time_to_seconds
from kr6_description.ros.service_thread import NotForTheExecutor, take_waiting
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import ErrorCodes
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.program import load_program
from ros_bench import cpu_seconds, verdict

PHYSICS_DT = 1e-3
JOINT_STATES_HZ = 250.0
GOALS = 5
READY_TIMEOUT_S = 120.0
PROGRAM_TIMEOUT_S = 300.0
RTF_TOLERANCE = 0.005
RATE_TOLERANCE = 0.01
#: Goal poses: tool0 this far (m, y of base_link) either side of the start pose.
GOAL_OFFSET_M = 0.1


def machine_busy_s() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine since boot, all cores."""
    with open("/proc/stat", encoding="ascii") as stat:
        values = [int(v) for v in stat.readline().split()[1:]]
    tick = os.sysconf("SC_CLK_TCK")
    idle = values[3] + values[4]
    return (sum(values) - idle) / tick, sum(values) / tick


@dataclass
class Robot:
    """One robot's stack (its own domain) and this client's node on that domain."""

    index: int
    lease: DomainLease
    procs: dict[str, NodeProcess]
    session: ClientSession
    goal_pub: object
    motion: ActionClient
    #: (header stamp: sim_robot's wall clock at publication, s; values)
    status: list[tuple[float, dict[str, str]]] = field(default_factory=list)
    state_sub: object = None
    states: list[float] = field(default_factory=list)   # header stamps (s)
    last_velocity: float = 0.0
    windows: list[float] = field(default_factory=list)  # receive times (monotonic s)

    def spin_once(self) -> None:
        self.session.executor.spin_once(timeout_sec=0.0)
        self.take_states()

    def take_states(self) -> None:
        """/joint_states polled as CDR bytes (as the recorder takes them: a callback per
        message in this one client would lose messages of 4 robots on 2 cores)."""
        taken = take_waiting(self.state_sub)
        if taken:
            self.states += [header_stamp_ns(data) * 1e-9 for data, _info in taken]
            last = deserialize_message(taken[-1][0], JointState)
            self.last_velocity = float(np.abs(last.velocity).max())

    def latest_status(self) -> dict[str, str]:
        return self.status[-1][1] if self.status else {}

    def close(self) -> None:
        for proc in reversed(list(self.procs.values())):
            proc.stop()
        self.motion.destroy()
        self.session.close()
        self.lease.release()


def start_robot(index: int, log_dir: Path, tool: str, record: bool) -> Robot:
    """The whole stack of one robot on a leased domain, and a client node on it."""
    lease = lease_domain()
    robot_dir = log_dir / f"robot{index}"
    procs = {}
    for name in STACK:
        ros_args = {"motion_server": ["-p", f"tool:={tool}"],
                    "robot_state_publisher": ["-p", f"tool:={tool}"],
                    "foxglove_bridge": ["-p", "port:=0"]}.get(name)  # any free port
        procs[name] = NodeProcess.start(name, node_command(name, ros_args), lease.env,
                                        robot_dir)
    if record:
        procs["kr6_record"] = NodeProcess.start(
            "kr6_record", node_command("kr6_record", None, [str(robot_dir / "bag")]),
            lease.env, robot_dir)
    session = ClientSession(f"kr6_bench_robots_{index}", lease.domain_id)
    node = session.node
    robot = Robot(index, lease, procs, session,
                  node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND),
                  ActionClient(node, ExecuteMotion, names.EXECUTE_MOTION))

    robot.state_sub = node.create_subscription(
        JointState, names.JOINT_STATES, lambda _data: None, qos.STATE_POLLED, raw=True,
        callback_group=NotForTheExecutor())
    node.create_subscription(
        DiagnosticArray, names.SIM_STATUS,
        lambda m: robot.status.append((time_to_seconds(m.header.stamp),
                                       {kv.key: kv.value for kv in m.status[0].values})),
        qos.STATE)
    node.create_subscription(JointTrajectory, names.JTC_JOINT_TRAJECTORY,
                             lambda _m: robot.windows.append(time.monotonic()), qos.COMMAND)
    return robot


def spin_all(robots: list[Robot], until, timeout_s: float) -> bool:
    """Spin every robot's client until ``until()`` holds (bounded)."""
    deadline = time.monotonic() + timeout_s
    while not until():
        if time.monotonic() > deadline:
            return False
        for robot in robots:
            robot.spin_once()
        time.sleep(0.001)
    return True


def ready(robot: Robot) -> bool:
    return (bool(robot.status) and len(robot.states) > 10
            and robot.goal_pub.get_subscription_count() > 0
            and robot.motion.server_is_ready()
            and all(p.alive() for p in robot.procs.values()))


def at_rest(robots: list[Robot]) -> bool:
    now = time.monotonic()
    return all(r.last_velocity < 1e-3 and (not r.windows or now - r.windows[-1] > 0.5)
               for r in robots)


def goal_latencies(robots: list[Robot], tool: str) -> np.ndarray:
    """Goal pose -> first window at this client (s), every robot at once, GOALS times."""
    kin = Kinematics(tool=tool)
    X_start = kin.forward_kinematics(np.array(load_program().start_joints))
    latencies = []
    for k in range(GOALS):
        spin_all(robots, lambda: at_rest(robots), 15.0)
        X = X_start.copy()
        X[1, 3] += GOAL_OFFSET_M if k % 2 else -GOAL_OFFSET_M
        msg = PoseStamped(pose=pose_from_matrix(X))
        msg.header.frame_id = "base_link"
        for robot in robots:
            robot.windows.clear()
        sent = time.monotonic()
        for robot in robots:
            robot.goal_pub.publish(msg)
        spin_all(robots, lambda: all(r.windows for r in robots), 2.0)
        latencies += [r.windows[0] - sent for r in robots if r.windows]
    spin_all(robots, lambda: at_rest(robots), 15.0)
    return np.array(latencies)


@dataclass
class Figures:
    """What one N measured."""

    n: int
    machine_cpu: float            # fraction of one core (nproc cores in all)
    stack_cpu: float              # the stacks' processes, fraction of one core
    rtf: list[float]
    missed: list[int]
    stalls: list[int]
    worst_lag_ms: list[float]
    js_rate: list[float]
    deviation_mm: list[float]
    stream_stalled: list[bool]
    ok: list[bool]
    latency: np.ndarray
    drops: list[int]
    program_wall_s: float

    def holds_real_time(self) -> bool:
        return (all(abs(r - 1.0) <= RTF_TOLERANCE for r in self.rtf)
                and not any(self.missed) and all(self.ok)
                and all(abs(h / JOINT_STATES_HZ - 1.0) <= RATE_TOLERANCE for h in self.js_rate)
                and not any(self.drops))


def run_program_everywhere(robots: list[Robot]) -> tuple[list, float, float, float]:
    """The milling program on every robot at once: (results, wall s, machine CPU, stack
    CPU), CPU as fractions of one core over the program."""
    goal = program_goal(load_program())
    pids = [p.pid for r in robots for p in r.procs.values()]
    busy0, _ = machine_busy_s()
    cpu0 = sum(cpu_seconds(pid) for pid in pids)
    t0 = time.monotonic()
    sent = [r.motion.send_goal_async(goal) for r in robots]
    spin_all(robots, lambda: all(s.done() for s in sent), 20.0)
    handles = [s.result() if s.done() else None for s in sent]
    futures = [h.get_result_async() if h is not None and h.accepted else None
               for h in handles]
    spin_all(robots, lambda: all(f is None or f.done() for f in futures), PROGRAM_TIMEOUT_S)
    wall = time.monotonic() - t0
    busy1, _ = machine_busy_s()
    cpu1 = sum(cpu_seconds(pid) for pid in pids)
    results = [f.result().result if f is not None and f.done() else None for f in futures]
    return results, wall, (busy1 - busy0) / wall, (cpu1 - cpu0) / wall


def recorder_drops(robot: Robot) -> int:
    """Drops the recorder of ``robot`` reported in its summary (after it stopped)."""
    summaries = list((robot.procs["kr6_record"].log_path.parent).glob("bag*.summary.json"))
    if not summaries:
        return -1
    return int(json.loads(summaries[0].read_text()).get("drops", -1))


def measure(n: int, tool: str, record: bool) -> Figures:
    log_dir = Path(tempfile.mkdtemp(prefix=f"kr6-bench-robots-{n}-"))
    robots: list[Robot] = []
    try:
        for k in range(n):
            robots.append(start_robot(k, log_dir, tool, record))
        if not spin_all(robots, lambda: all(ready(r) for r in robots), READY_TIMEOUT_S):
            raise SystemExit(f"N={n}: the stacks did not come up:\n" + "\n".join(
                p.tail() for r in robots for p in r.procs.values() if not p.alive()))
        spin_all(robots, lambda: False, 3.0)
        latency = goal_latencies(robots, tool)
        before = [dict(r.latest_status()) for r in robots]
        before_wall = [r.status[-1][0] for r in robots]
        first_state = [len(r.states) for r in robots]
        results, wall, machine, stack = run_program_everywhere(robots)
        spin_all(robots, lambda: False, 2.5)
        after = [r.latest_status() for r in robots]
        after_wall = [r.status[-1][0] for r in robots]
        rtf, missed, stalls, lag, rate = [], [], [], [], []
        for r, b, a, bw, aw, s0 in zip(robots, before, after, before_wall, after_wall,
                                       first_state):
            rtf.append((float(a["sim_time"]) - float(b["sim_time"])) / (aw - bw))
            missed.append(round(float(a["sim_time"]) / PHYSICS_DT) - int(a["steps"]))
            stalls.append(int(a["stalls"]) - int(b["stalls"]))
            lag.append(float(a["worst_lag_ms"]))
            got = r.states[s0:]
            rate.append((len(got) - 1) / (got[-1] - got[0]) if len(got) > 1 else 0.0)
        ok = [res is not None and res.error_code.val == ErrorCodes.SUCCESS for res in results]
        deviation = [res.max_deviation_on_path * 1e3 if res is not None else float("nan")
                     for res in results]
        stalled = [res is not None and "stream stalled" in res.message for res in results]
        drops = []
        if record:
            for r in robots:
                r.procs["kr6_record"].stop()
                drops.append(recorder_drops(r))
        return Figures(n, machine, stack, rtf, missed, stalls, lag, rate, deviation, stalled,
                       ok, latency, drops, wall)
    finally:
        for robot in robots:
            robot.close()
        shutil.rmtree(log_dir, ignore_errors=True)


def report(f: Figures, base: Figures | None) -> None:
    cores = os.cpu_count() or 1
    per_robot = f.stack_cpu / f.n
    print(f"\n== N = {f.n} robot(s): milling program on every one at once "
          f"({f.program_wall_s:.1f} s wall) ==")
    line = (f"CPU: whole machine {f.machine_cpu * 100:.0f} % of {cores * 100} % "
            f"(other load included); the stacks {f.stack_cpu * 100:.0f} %, "
            f"{per_robot * 100:.1f} % per robot")
    if base is not None:
        line += f" ({per_robot / (base.stack_cpu / base.n):.2f}x N=1's per robot)"
    print(line)
    for k in range(f.n):
        print(f"  robot {k}: RTF {f.rtf[k]:.4f}, missed steps {f.missed[k]}, host stalls "
              f"{f.stalls[k]} (worst lag {f.worst_lag_ms[k]:.0f} ms), /joint_states "
              f"{f.js_rate[k]:.1f} Hz, path deviation {f.deviation_mm[k]:.3f} mm"
              f"{' (stream stalled)' if f.stream_stalled[k] else ''}"
              f"{'' if f.ok[k] else ' PROGRAM FAILED'}"
              + (f", recorder drops {f.drops[k]}" if f.drops else ""))
    p50 = float(np.median(f.latency)) if f.latency.size else float("nan")
    line = (f"goal pose -> first window: p50 {p50 * 1e3:.1f} ms, max "
            f"{f.latency.max() * 1e3 if f.latency.size else float('nan'):.1f} ms over "
            f"{f.latency.size} goals")
    if base is not None and base.latency.size:
        line += f" ({p50 / float(np.median(base.latency)):.2f}x N=1's)"
    print(line)
    print(f"holds real time (every RTF 1 +- {RTF_TOLERANCE}, no missed step, "
          f"/joint_states within {RATE_TOLERANCE * 100:.0f} % of {JOINT_STATES_HZ:.0f} Hz, "
          f"no drop): {verdict(f.holds_real_time())}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="1,2,4,8",
                        help="comma-separated N to measure (default 1,2,4,8)")
    parser.add_argument("--no-record", action="store_true", help="no recorder per robot")
    args = parser.parse_args()
    counts = [int(n) for n in args.robots.split(",")]
    tool = load_program().tool
    print(f"cost per robot: N = {counts}, the whole stack per robot on its own ROS domain"
          f"{'' if args.no_record else ' with a recorder each'}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    figures: list[Figures] = []
    for n in counts:
        figures.append(measure(n, tool, not args.no_record))
        report(figures[-1], figures[0] if figures[0].n == 1 and n != 1 else None)
    holding = [f.n for f in figures if f.holds_real_time()]
    failing = [f.n for f in figures if not f.holds_real_time()]
    print(f"\nholds real time at N = {holding or 'none'}"
          + (f"; stops at N = {min(failing)} (also failing: {failing})" if failing
             else " (every N measured)"))


if __name__ == "__main__":
    main()
