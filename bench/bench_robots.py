"""``./kr6 bench robots``: the cost per robot, N robots running the milling program.

For each N (default 1, 2, 4, 8) it brings up a cell of N robots as ``./kr6 up --robots N
--record BAG`` does (:func:`kr6_bringup_scripts.bringup.up`): the whole stack per robot
(robot_state_publisher, kinematics_server, dynamics_server, sim_robot, motion_server) in
the namespaces ``/robot1`` .. ``/robotN``, one foxglove_bridge and ONE recorder
recording every robot, all on one private ROS domain; this client is one node on it.
Then:

* goal pose -> first motion: a goal pose to every robot at the same instant, the first
  window of its motion on ``joint_trajectory_controller/joint_trajectory`` at this
  client (p50 over the goals and robots, as ``bench_motion``);
* the thesis's milling program on every robot at the same time, and meanwhile: CPU of
  the whole machine (``/proc/stat``, of ``nproc`` x 100 %) and of the cell's processes,
  each sim's real-time factor, missed physics steps (steps run against simulated
  time), host stalls and worst step lag, the ``/joint_states`` this client received per
  second of their stamps (a lost message lowers it), the path deviation each program
  reports and the recording's drops per robot (:func:`recorder_drops`: the recorder's
  sequence gaps of the robot's topics, and its ``/tf`` messages missing from the bag,
  matched by stamp to its recorded ``/joint_states``; other topics outside the
  namespaces counted apart).

Real-time factor: the slope (least squares) of the sim's steps x physics dt over the
wall clock, both from the sim's own 1 Hz ``kr6/sim/status`` snapshots (``steps``; the
header stamp, sim_robot's wall clock at publication) published during the program. A
sim caught behind by a host stall at one snapshot moves the slope by a fraction of
what it moves the quotient of two snapshots.

N = 1, measured in the same run, is the baseline: per N the CPU per robot and the
latency are printed as ratios to it, and the verdict says whether N robots still hold
real time (issue 14's targets: every sim RTF 1.000 +- 0.005, no missed step,
``/joint_states`` within 1 % of 250 Hz, no recorder drop; host stalls caught up are
printed, not judged): the first N that does not is where this machine stops holding
real time.
"""

from __future__ import annotations

import argparse
import contextlib
import io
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
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory

from kr6_bringup_scripts import bringup
from kr6_bringup_scripts.bag.cdr import header_stamp_ns
from kr6_bringup_scripts.bag.metadata import summary_path
from kr6_bringup_scripts.bag.tools import iter_messages
from kr6_bringup_scripts.domain import lease_domain
from kr6_bringup_scripts.processes import pid_alive
from kr6_bringup_scripts.program_runner import program_goal
from kr6_description.ros import names, qos
from kr6_description.ros.client import ClientSession
from kr6_description.ros.conversions import pose_from_matrix, status_values, time_to_seconds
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
    """One robot of the cell (``namespace``) as this client's node sees it."""

    namespace: str
    goal_pub: object
    motion: ActionClient
    state_sub: object
    #: (header stamp: sim_robot's wall clock at publication, s; values)
    status: list[tuple[float, dict[str, str]]] = field(default_factory=list)
    states: list[float] = field(default_factory=list)   # header stamps (s)
    last_velocity: float = 0.0
    windows: list[float] = field(default_factory=list)  # receive times (monotonic s)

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


@dataclass
class Cell:
    """N robots brought up by ``bringup.up`` on one domain, and this client's node."""

    runs_dir: Path
    bag: Path
    session: ClientSession
    robots: list[Robot]
    pids: dict[str, int]          # node key (``robot1/sim_robot``, ``kr6_record``) -> pid

    def spin_once(self) -> None:
        self.session.executor.spin_once(timeout_sec=0.0)
        for robot in self.robots:
            robot.take_states()

    def alive(self) -> bool:
        return all(pid_alive(pid) for pid in self.pids.values())

    def close_client(self) -> None:
        """This client's action clients and session; idempotent."""
        for robot in self.robots:
            robot.motion.destroy()
        self.robots = []
        self.session.close()

    def stop(self) -> str:
        """``./kr6 down`` of the cell (the recorder last: its summary is written); its
        output."""
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            bringup.down(self.runs_dir)
        return out.getvalue()


def robot_client(session: ClientSession, namespace: str) -> Robot:
    """This client's endpoints of the robot in ``namespace`` (fully qualified names)."""
    node = session.node

    def resolve(name: str) -> str:
        return names.resolve(name, namespace)

    robot = Robot(namespace,
                  node.create_publisher(PoseStamped, resolve(names.GOAL_POSE), qos.COMMAND),
                  ActionClient(node, ExecuteMotion, resolve(names.EXECUTE_MOTION)),
                  node.create_subscription(JointState, resolve(names.JOINT_STATES),
                                           lambda _data: None, qos.STATE_POLLED, raw=True,
                                           callback_group=NotForTheExecutor()))
    node.create_subscription(
        DiagnosticArray, resolve(names.SIM_STATUS),
        lambda m: robot.status.append((time_to_seconds(m.header.stamp), status_values(m))),
        qos.STATE)
    node.create_subscription(JointTrajectory, resolve(names.JTC_JOINT_TRAJECTORY),
                             lambda _m: robot.windows.append(time.monotonic()), qos.COMMAND)
    return robot


def start_cell(n: int, domain_id: int, work_dir: Path, tool: str, record: bool) -> Cell:
    """``./kr6 up --robots n [--record BAG]`` on ``domain_id`` (bring-up's own code: the
    namespaces, base poses, one bridge and one recorder of every robot), and a client."""
    runs_dir = work_dir / "runs"
    bag = work_dir / "cell.mcap"
    namespaces = [f"/robot{k}" for k in range(1, n + 1)]
    params = {"motion_server": [f"tool:={tool}"], "robot_state_publisher": [f"tool:={tool}"],
              "foxglove_bridge": ["port:=0"]}           # any free port: the host is shared
    out = io.StringIO()
    with contextlib.redirect_stdout(out):               # its status table: not a figure
        rc = bringup.up(list(bringup.STACK), domain_id, str(bag) if record else None,
                        runs_dir / "cell", ready_timeout_s=READY_TIMEOUT_S, params=params,
                        namespaces=namespaces)
    if rc != 0:
        raise SystemExit(f"N={n}: the cell did not come up (see above)\n{out.getvalue()}")
    session = ClientSession("kr6_bench_robots", domain_id)
    robots = [robot_client(session, ns) for ns in namespaces]
    pids = {rec.name: rec.pid for rec in bringup.stack_records(runs_dir)}
    return Cell(runs_dir, bag, session, robots, pids)


def spin_all(cell: Cell, until, timeout_s: float) -> bool:
    """Spin this client until ``until()`` holds (bounded)."""
    deadline = time.monotonic() + timeout_s
    while not until():
        if time.monotonic() > deadline:
            return False
        cell.spin_once()
        time.sleep(0.001)
    return True


def ready(robot: Robot) -> bool:
    return (bool(robot.status) and len(robot.states) > 10
            and robot.goal_pub.get_subscription_count() > 0
            and robot.motion.server_is_ready())


def at_rest(robots: list[Robot]) -> bool:
    now = time.monotonic()
    return all(r.last_velocity < 1e-3 and (not r.windows or now - r.windows[-1] > 0.5)
               for r in robots)


def goal_latencies(cell: Cell, tool: str) -> np.ndarray:
    """Goal pose -> first window at this client (s), every robot at once, GOALS times."""
    robots = cell.robots
    kin = Kinematics(tool=tool)
    X_start = kin.forward_kinematics(np.array(load_program().start_joints))
    latencies = []
    for k in range(GOALS):
        spin_all(cell, lambda: at_rest(robots), 15.0)
        X = X_start.copy()
        X[1, 3] += GOAL_OFFSET_M if k % 2 else -GOAL_OFFSET_M
        msgs = []
        for robot in robots:
            msg = PoseStamped(pose=pose_from_matrix(X))
            msg.header.frame_id = names.frame_prefix(robot.namespace) + "base_link"
            msgs.append(msg)
            robot.windows.clear()
        sent = time.monotonic()
        for robot, msg in zip(robots, msgs):
            robot.goal_pub.publish(msg)
        spin_all(cell, lambda: all(r.windows for r in robots), 2.0)
        latencies += [r.windows[0] - sent for r in robots if r.windows]
    spin_all(cell, lambda: at_rest(robots), 15.0)
    return np.array(latencies)


@dataclass
class Figures:
    """What one N measured."""

    n: int
    machine_cpu: float            # fraction of one core (nproc cores in all)
    stack_cpu: float              # the cell's processes, fraction of one core
    rtf: list[float]
    rtf_snapshots: list[int]      # status snapshots the RTF is fitted to
    missed: list[int]
    stalls: list[int]
    worst_lag_ms: list[float]
    js_rate: list[float]
    deviation_mm: list[float]
    stream_stalled: list[bool]
    ok: list[bool]
    latency: np.ndarray
    drops: list[int]              # the recorder's, per robot (its namespace's topics)
    shared_drops: dict[str, int]  # ... of the other topics outside them, by topic
    program_wall_s: float

    def holds_real_time(self) -> bool:
        return (all(abs(r - 1.0) <= RTF_TOLERANCE for r in self.rtf)
                and not any(self.missed) and all(self.ok)
                and all(abs(h / JOINT_STATES_HZ - 1.0) <= RATE_TOLERANCE for h in self.js_rate)
                and not any(self.drops) and not self.shared_drops)


def run_program_everywhere(cell: Cell) -> tuple[list, float, float, float, tuple[float, float]]:
    """The milling program on every robot at once: (results, wall s, machine CPU, cell
    CPU, (start, end) on the wall clock (s since the epoch, as status stamps)), CPU as
    fractions of one core over the program."""
    robots = cell.robots
    goal = program_goal(load_program())
    pids = list(cell.pids.values())
    busy0, _ = machine_busy_s()
    cpu0 = sum(cpu_seconds(pid) for pid in pids)
    t0, wall0 = time.monotonic(), time.time()
    sent = [r.motion.send_goal_async(goal) for r in robots]
    spin_all(cell, lambda: all(s.done() for s in sent), 20.0)
    handles = [s.result() if s.done() else None for s in sent]
    futures = [h.get_result_async() if h is not None and h.accepted else None
               for h in handles]
    spin_all(cell, lambda: all(f is None or f.done() for f in futures), PROGRAM_TIMEOUT_S)
    wall = time.monotonic() - t0
    busy1, _ = machine_busy_s()
    cpu1 = sum(cpu_seconds(pid) for pid in pids)
    results = [f.result().result if f is not None and f.done() else None for f in futures]
    return results, wall, (busy1 - busy0) / wall, (cpu1 - cpu0) / wall, (wall0, time.time())


def window_rtf(status: list[tuple[float, dict[str, str]]], start: float, end: float
               ) -> tuple[float, int]:
    """(real-time factor, snapshots used): least-squares slope of steps x PHYSICS_DT
    over the status stamps (wall s) of the snapshots published in [start, end]."""
    inside = [(stamp, int(values["steps"])) for stamp, values in status
              if start <= stamp <= end]
    if len(inside) < 2:
        return float("nan"), len(inside)
    wall = np.array([w for w, _ in inside])
    sim = np.array([k for _, k in inside], dtype=float) * PHYSICS_DT
    return float(np.polyfit(wall - wall[0], sim - sim[0], 1)[0]), len(inside)


def recorder_drops(bag: Path, namespaces: list[str]) -> tuple[list[int], dict[str, int]]:
    """Drops of the recording: per namespace, the recorder's own count (sequence gaps of
    the topics under it, ``FILE.summary.json``; -1 if it could not count one of them)
    plus that robot's ``/tf`` messages missing from the bag; and of the other topics
    outside the namespaces with a counted drop, by topic; -1 each without a summary.

    ``/tf`` has one writer per robot, whose sequence numbers the recorder cannot tell
    apart (its count there is unknown), so it is checked here from the bag itself:
    robot_state_publisher stamps each TFMessage with the stamp of its ``/joint_states``
    message, so every recorded ``NS/joint_states`` stamp between that robot's first and
    last recorded ``/tf`` stamp must have its ``/tf`` message (frames ``NS/...``).
    """
    path = summary_path(bag)
    if not path.exists():
        return [-1] * len(namespaces), {"(no recorder summary)": -1}
    per_ns = tf_missing(bag, namespaces)
    unknown = set()
    shared: dict[str, int] = {}
    for topic, t in json.loads(path.read_text())["topics"].items():
        owner = next((ns for ns in namespaces if topic.startswith(ns + "/")), None)
        if owner is not None and t["drops"] is None:
            unknown.add(owner)
        elif owner is not None:
            per_ns[owner] += int(t["drops"])
        elif t["drops"] and topic != "/tf":
            shared[topic] = int(t["drops"])
    return [-1 if ns in unknown else per_ns[ns] for ns in namespaces], shared


def tf_missing(bag: Path, namespaces: list[str]) -> dict[str, int]:
    """Per namespace: its recorded /joint_states stamps (within its recorded /tf span)
    without a recorded /tf message of the same stamp."""
    states = {ns: set() for ns in namespaces}
    tf = {ns: set() for ns in namespaces}
    topics = {ns + "/joint_states": ns for ns in namespaces}
    for channel, _schema, message in iter_messages(bag, [*topics, "/tf"]):
        if channel.topic == "/tf":
            msg = deserialize_message(message.data, TFMessage)
            if msg.transforms:
                frame = "/" + msg.transforms[0].child_frame_id
                owner = next((ns for ns in namespaces if frame.startswith(ns + "/")), None)
                if owner is not None:
                    stamp = msg.transforms[0].header.stamp
                    tf[owner].add(stamp.sec * 1_000_000_000 + stamp.nanosec)
        else:
            stamp = header_stamp_ns(message.data)
            if stamp is not None:
                states[topics[channel.topic]].add(stamp)
    missing = {}
    for ns in namespaces:
        if not tf[ns]:
            missing[ns] = len(states[ns])
            continue
        lo, hi = min(tf[ns]), max(tf[ns])
        missing[ns] = len({t for t in states[ns] if lo <= t <= hi} - tf[ns])
    return missing


def measure(n: int, tool: str, record: bool) -> Figures:
    work_dir = Path(tempfile.mkdtemp(prefix=f"kr6-bench-robots-{n}-"))
    cell: Cell | None = None
    try:
        with lease_domain() as lease:
            try:
                cell = start_cell(n, lease.domain_id, work_dir, tool, record)
                robots = cell.robots
                if not spin_all(cell, lambda: all(ready(r) for r in robots) and cell.alive(),
                                READY_TIMEOUT_S):
                    dead = [key for key, pid in cell.pids.items() if not pid_alive(pid)]
                    missing = [f"{r.namespace} (status {len(r.status)}, /joint_states "
                               f"{len(r.states)}, goal pose subscribers "
                               f"{r.goal_pub.get_subscription_count()}, action server "
                               f"{'ready' if r.motion.server_is_ready() else 'not ready'})"
                               for r in robots if not ready(r)]
                    raise SystemExit(f"N={n}: this client does not reach every robot within "
                                     f"{READY_TIMEOUT_S:.0f} s: {', '.join(missing) or '-'}; "
                                     f"exited: {', '.join(dead) or '-'}")
                spin_all(cell, lambda: False, 3.0)
                latency = goal_latencies(cell, tool)
                results, wall, machine, stack, (start, end) = run_program_everywhere(cell)
                spin_all(cell, lambda: False, 2.5)
                before_stalls = [next((int(v["stalls"]) for stamp, v in reversed(r.status)
                                       if stamp < start), 0) for r in robots]
                rtf, used, missed, stalls, lag, rate = [], [], [], [], [], []
                for r, stalls0 in zip(robots, before_stalls):
                    fit, k = window_rtf(r.status, start, end)
                    rtf.append(fit)
                    used.append(k)
                    a = r.latest_status()
                    missed.append(round(float(a["sim_time"]) / PHYSICS_DT) - int(a["steps"]))
                    stalls.append(int(a["stalls"]) - stalls0)
                    lag.append(float(a["worst_lag_ms"]))
                    got = [s for s in r.states if start <= s <= end]
                    rate.append((len(got) - 1) / (got[-1] - got[0]) if len(got) > 1 else 0.0)
                ok = [res is not None and res.error_code.val == ErrorCodes.SUCCESS
                      for res in results]
                deviation = [res.max_deviation_on_path * 1e3 if res is not None
                             else float("nan") for res in results]
                stalled = [res is not None and "stream stalled" in res.message
                           for res in results]
                cell.close_client()
                cell.stop()
                drops, shared = (recorder_drops(cell.bag, [r.namespace for r in robots])
                                 if record else ([], {}))
                return Figures(n, machine, stack, rtf, used, missed, stalls, lag, rate,
                               deviation, stalled, ok, latency, drops, shared, wall)
            finally:
                if cell is not None:
                    cell.close_client()
                    cell.stop()
                else:
                    with contextlib.redirect_stdout(io.StringIO()):
                        bringup.down(work_dir / "runs")
    finally:
        shutil.rmtree(work_dir, ignore_errors=True)


def report(f: Figures, base: Figures | None) -> None:
    cores = os.cpu_count() or 1
    per_robot = f.stack_cpu / f.n
    print(f"\n== N = {f.n} robot(s): milling program on every one at once "
          f"({f.program_wall_s:.1f} s wall) ==")
    line = (f"CPU: whole machine {f.machine_cpu * 100:.0f} % of {cores * 100} % "
            f"(other load included); the cell {f.stack_cpu * 100:.0f} %, "
            f"{per_robot * 100:.1f} % per robot")
    if base is not None:
        line += f" ({per_robot / (base.stack_cpu / base.n):.2f}x N=1's per robot)"
    print(line)
    for k in range(f.n):
        print(f"  robot{k + 1}: RTF {f.rtf[k]:.4f} ({f.rtf_snapshots[k]} snapshots), "
              f"missed steps {f.missed[k]}, host stalls "
              f"{f.stalls[k]} (worst lag {f.worst_lag_ms[k]:.0f} ms), /joint_states "
              f"{f.js_rate[k]:.1f} Hz, path deviation {f.deviation_mm[k]:.3f} mm"
              f"{' (stream stalled)' if f.stream_stalled[k] else ''}"
              f"{'' if f.ok[k] else ' PROGRAM FAILED'}"
              + (f", recorded drops {f.drops[k]} (its topics and its /tf)" if f.drops else ""))
    if f.drops:
        print(f"  other topics outside the robots' namespaces (/tf_static, /rosout, ...): "
              f"recorder drops {sum(f.shared_drops.values())}"
              + "".join(f", {topic} {k}" for topic, k in f.shared_drops.items()))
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
    parser.add_argument("--no-record", action="store_true", help="no recorder")
    args = parser.parse_args()
    counts = [int(n) for n in args.robots.split(",")]
    tool = load_program().tool
    print(f"cost per robot: N = {counts}, the whole stack per robot in /robot1 .. /robotN "
          f"on one private ROS domain, one foxglove_bridge"
          f"{'' if args.no_record else ' and one recorder of every robot'}; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    print(f"RTF: least-squares slope of each sim's steps x {PHYSICS_DT * 1e3:g} ms over its "
          "wall clock, from its 1 Hz kr6/sim/status snapshots (steps, header stamp) during "
          "the program; "
          "/joint_states Hz: messages this client took per second of their stamps, "
          "during the program")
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
