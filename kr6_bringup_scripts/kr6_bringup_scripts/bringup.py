"""Launch-free bring-up: ``./kr6 up``, ``./kr6 status``, ``./kr6 down``.

``up`` starts every node of the stack as its own process, waits (bounded) until each
is ready — its service answers, ``/joint_states`` flows, the URDF is latched — prints a
status table and returns 0, or non-zero with the failing node's last log lines. The
run directory (``runs/<timestamp>-up/``, ``runs/current`` points at the newest) holds
one log per node and ``state.json`` that ``status`` and ``down`` read.

``up --namespace robot1`` starts the robot's nodes in ``/robot1`` (names
``/robot1/joint_states`` ..., frames ``robot1/base_link`` ... placed in ``world``);
``up --robots N`` starts N such stacks, ``/robot1`` .. ``/robotN``, their bases ``--spacing``
apart along world's y axis. One foxglove_bridge (and one recorder) serves them all, from
the root namespace. Nodes of a namespace are named ``robot1/sim_robot`` in the table and
in ``--param`` (``--param sim_robot:...`` sets it for every robot).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from kr6_bringup_scripts.domain import DomainLease, lease_domain, ros_environment
from kr6_bringup_scripts.processes import (NodeProcess, node_command, pid_alive, stop_pid)
from kr6_description.ros.names import normalize_namespace

STACK = ("robot_state_publisher", "kinematics_server", "dynamics_server",
         "sim_robot", "motion_server", "foxglove_bridge")
#: Nodes that serve the whole graph, started once in the root namespace.
SHARED = ("foxglove_bridge", "kr6_record")
#: ``--robots``: base_link of robot k+1 is k times this far along world's y axis (m).
DEFAULT_SPACING_M = 2.0
READY_TIMEOUT_S = 30.0
#: A readiness request unanswered this long (s) is sent again.
READY_RESEND_S = 1.0
DEFAULT_RUNS_DIR = Path(os.environ.get("KR6_RUNS_DIR", Path.cwd() / "runs"))

#: ``--sim-time``: sim_robot's clock modes that publish a simulated /clock (realtime:
#: paced at its ``real_time_factor``).
SIM_TIME_MODES = ("fast", "lockstep", "realtime")
#: /clock rate on simulated time (Hz of simulated time): every node takes each /clock in
#: a Python callback, and fast mode runs tens of times the wall clock.
SIM_CLOCK_RATE_HZ = 20.0
#: motion_server on simulated time (s of simulated time): a wall-clock delay of the
#: streamer, or of a first window on its way, counts as many times as the simulation
#: outruns the wall clock (and a lock-step sim may be stepped by seconds at once), so
#: the lead and the start lead are seconds long; windows twice as long as their period
#: keep the controller's cost per simulated second as on the wall clock.
SIM_WINDOW_PERIOD_S = 2.0
SIM_WINDOW_LEAD_S = 4.0
SIM_START_LEAD_S = 5.0


def sim_time_params(mode: str, names: list[str]) -> dict[str, list[str]]:
    """Parameters of a stack on simulated time: every node follows /clock, sim_robot
    runs ``mode`` (fast | lockstep | realtime) and publishes it, motion_server streams long
    windows (the same plan samples: the same motion)."""
    if mode not in SIM_TIME_MODES:
        raise ValueError(f"sim time '{mode}' is not one of {SIM_TIME_MODES}")
    params = {name: ["use_sim_time:=true"] for name in names}
    if "sim_robot" in params:
        params["sim_robot"] += [f"clock:={mode}", "publish_clock:=true",
                                f"clock_publish_rate:={SIM_CLOCK_RATE_HZ}"]
    if "motion_server" in params:
        params["motion_server"] += [f"window_period:={SIM_WINDOW_PERIOD_S}",
                                    f"window_lead:={SIM_WINDOW_LEAD_S}",
                                    f"start_lead:={SIM_START_LEAD_S}"]
    return params


class BringupError(RuntimeError):
    """A node of the stack did not come up; the message carries its last log lines."""


@dataclass
class NodeRecord:
    """One started node as ``state.json`` stores it."""

    name: str
    pid: int
    log: str
    ready_s: float | None = None


@dataclass(frozen=True)
class StackNode:
    """One node to start: its name and namespace; ``key`` names it in the table."""

    name: str
    namespace: str = "/"

    @property
    def key(self) -> str:
        prefix = self.namespace.strip("/")
        return f"{prefix}/{self.name}" if prefix else self.name


def stack_nodes(names: list[str], namespaces: list[str]) -> list[StackNode]:
    """The nodes of ``names`` in every namespace; the shared ones once, in the root."""
    nodes = [StackNode(n, ns) for ns in namespaces for n in names if n not in SHARED]
    return nodes + [StackNode(n) for n in names if n in SHARED]


def _ready_checks(nodes: list[StackNode], record_file: str | None, lockstep: bool = False):
    """A probe session on the domain and one readiness predicate per node (by key; a
    lock-step sim_robot publishes only when stepped: its step service answers instead)."""
    from rclpy.action import ActionClient
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from kr6_description.ros import names as wire
    from kr6_description.ros import qos
    from kr6_description.ros.client import ClientSession
    from kr6_interfaces.action import ExecuteMotion
    from kr6_interfaces.srv import GetInverseDynamics, GetPositionFK, StepSimulation

    session = ClientSession("kr6_bringup_probe")
    node = session.node
    seen: dict[str, bool] = {}
    pending: dict[str, tuple] = {}

    def received(msg_type, topic: str, profile) -> Callable[[], bool]:
        seen[topic] = False
        node.create_subscription(msg_type, topic, lambda _m: seen.__setitem__(topic, True),
                                 profile)
        return lambda: seen[topic]

    def service_answers(srv_type, srv_name: str) -> Callable[[], bool]:
        client = session.client(srv_type, srv_name)

        def check() -> bool:
            """Answered yet? A request unanswered for READY_RESEND_S is sent again (a
            server may drop the reply to a client it has not matched yet)."""
            future, sent = pending.get(srv_name, (None, 0.0))
            if future is not None and future.done():
                return True
            if future is not None and time.monotonic() - sent > READY_RESEND_S:
                client.remove_pending_request(future)
                future = None
            if future is None and client.service_is_ready():
                pending[srv_name] = (client.call_async(srv_type.Request()), time.monotonic())
            return False
        return check

    def check(stack_node: StackNode) -> Callable[[], bool]:
        def resolve(name: str) -> str:
            return wire.resolve(name, stack_node.namespace)
        if stack_node.name == "robot_state_publisher":
            return received(String, resolve(wire.ROBOT_DESCRIPTION), qos.LATCHED)
        if stack_node.name == "kinematics_server":
            return service_answers(GetPositionFK, resolve(wire.COMPUTE_FK))
        if stack_node.name == "dynamics_server":
            return service_answers(GetInverseDynamics, resolve(wire.COMPUTE_INVERSE_DYNAMICS))
        if stack_node.name == "sim_robot" and lockstep:
            return service_answers(StepSimulation, resolve(wire.SIM_STEP))
        if stack_node.name == "sim_robot":
            return received(JointState, resolve(wire.JOINT_STATES), qos.STATE)
        if stack_node.name == "motion_server":
            return ActionClient(node, ExecuteMotion, resolve(wire.EXECUTE_MOTION)
                                ).server_is_ready
        if stack_node.name == "foxglove_bridge":
            return received(DiagnosticArray, resolve(wire.BRIDGE_STATUS), qos.STATE)
        return lambda: record_file is not None and any(
            Path(record_file).parent.glob(Path(record_file).stem + "*"))

    return session, {n.key: check(n) for n in nodes}


def base_poses(namespaces: list[str], spacing_m: float) -> dict[str, list[float]]:
    """base_link of each robot in world (x y z roll pitch yaw): robot k+1 at
    ``k * spacing_m`` along y; nothing for the root namespace (no world frame)."""
    return {ns: [0.0, k * spacing_m, 0.0, 0.0, 0.0, 0.0]
            for k, ns in enumerate(namespaces) if ns != "/"}


def up(names: list[str], domain_id: int | None, record: str | None, run_dir: Path,
       foreground: bool = False, ready_timeout_s: float = READY_TIMEOUT_S,
       params: dict[str, list[str]] | None = None, namespaces: list[str] | None = None,
       spacing_m: float = DEFAULT_SPACING_M, sim_time: str | None = None) -> int:
    """Start the stack; returns the process exit code (0 = everything ready).

    ``params`` maps a node name (every namespace's) or key (``robot1/sim_robot``) to its
    ``name:=value`` ROS parameter overrides (after those of ``sim_time``: None = the wall
    clock, else fast | lockstep | realtime, :func:`sim_time_params`); ``namespaces``
    (default the root) are the robots, placed ``spacing_m`` apart in world.
    """
    namespaces = namespaces or ["/"]
    lease: DomainLease | None = None
    if domain_id is None and "ROS_DOMAIN_ID" not in os.environ:
        lease = lease_domain()
        domain_id = lease.domain_id
    elif domain_id is None:
        domain_id = int(os.environ["ROS_DOMAIN_ID"])
    env = ros_environment(domain_id)
    os.environ.update({"ROS_DOMAIN_ID": str(domain_id),
                       "ROS_AUTOMATIC_DISCOVERY_RANGE": env["ROS_AUTOMATIC_DISCOVERY_RANGE"]})
    run_dir.mkdir(parents=True, exist_ok=True)
    log_dir = run_dir / "logs"
    nodes = stack_nodes(list(names) + (["kr6_record"] if record else []), namespaces)
    poses = base_poses(namespaces, spacing_m)
    keep_lease = lease.fds if lease is not None else ()
    clock_params = sim_time_params(sim_time, list(names) + ["kr6_record"]) if sim_time else {}
    procs: dict[str, NodeProcess] = {}
    t0 = time.monotonic()
    for n in nodes:
        args = None
        if n.name == "kr6_record":
            args = [record, *(x for ns in namespaces if ns != "/" for x in ("--namespace", ns))]
        overrides = (clock_params.get(n.name, []) + list((params or {}).get(n.name, []))
                     + list((params or {}).get(n.key, [])))
        ros_args = [x for p in overrides for x in ("-p", p)]
        if n.namespace != "/":
            ros_args = ["-r", f"__ns:={n.namespace}", *ros_args]
            if n.name == "robot_state_publisher" and not any(
                    p.startswith("base_pose:=") for p in overrides):
                ros_args += ["-p", f"base_pose:={poses[n.namespace]}"]
        procs[n.key] = NodeProcess.start(
            n.name, node_command(n.name, ros_args, args), env,
            log_dir / n.namespace.strip("/") if n.namespace != "/" else log_dir,
            detach=not foreground, pass_fds=keep_lease)
    probe, checks = _ready_checks(nodes, record, sim_time == "lockstep")
    records = {key: NodeRecord(key, p.pid, str(p.log_path)) for key, p in procs.items()}
    failed: list[str] = []
    try:
        deadline = t0 + ready_timeout_s
        while time.monotonic() < deadline:
            probe.executor.spin_once(timeout_sec=0.05)
            for key, rec in records.items():
                if rec.ready_s is None and checks[key]():
                    rec.ready_s = time.monotonic() - t0
            dead = [key for key, p in procs.items() if not p.alive()]
            if dead or all(r.ready_s is not None for r in records.values()):
                break
        failed = [n for n, r in records.items() if r.ready_s is None]
    finally:
        probe.close()
    _write_state(run_dir, domain_id, list(records.values()), record, namespaces)
    print_table(list(records.values()), domain_id)
    if failed:
        for key, proc in procs.items():
            if key in failed:
                print(f"\n--- {key} did not come up within {ready_timeout_s:.0f} s "
                      f"({'exited' if not proc.alive() else 'still running'}); last log lines:"
                      f"\n{proc.tail()}", file=sys.stderr)
        for proc in procs.values():
            proc.stop()
        return 1
    if foreground:
        return _foreground(procs)
    return 0


def _foreground(procs: dict[str, NodeProcess]) -> int:
    print("stack running in the foreground: Ctrl-C stops every node", flush=True)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__("now", True))
    try:
        while not stop["now"] and all(p.alive() for p in procs.values()):
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    dead = [key for key, p in procs.items() if not p.alive()]
    for proc in reversed(list(procs.values())):
        proc.stop()
    if dead:
        print(f"stopped because {', '.join(dead)} exited", file=sys.stderr)
        return 1
    return 0


def _write_state(run_dir: Path, domain_id: int, records: list[NodeRecord],
                 record: str | None, namespaces: list[str]) -> None:
    state = {"domain_id": domain_id, "record": record, "started": time.time(),
             "namespaces": namespaces, "nodes": [asdict(r) for r in records]}
    (run_dir / "state.json").write_text(json.dumps(state, indent=2))
    current = run_dir.parent / "current"
    if current.is_symlink() or current.exists():
        current.unlink()
    current.symlink_to(run_dir.name)


def _read_state(runs_dir: Path) -> tuple[Path, dict]:
    run_dir = (runs_dir / "current").resolve()
    try:
        return run_dir, json.loads((run_dir / "state.json").read_text())
    except (OSError, ValueError):
        raise BringupError(f"no stack found under {runs_dir} (start one with ./kr6 up)") \
            from None


def stack_records(runs_dir: Path) -> list[NodeRecord]:
    """The nodes (key, pid, log) of the newest stack ``up`` started under ``runs_dir``;
    BringupError if there is none."""
    return [NodeRecord(**n) for n in _read_state(runs_dir)[1]["nodes"]]


def _current_stack(runs_dir: Path) -> tuple[list[NodeRecord], int] | None:
    """The nodes and domain of the newest stack, or None (said on stderr)."""
    try:
        _, state = _read_state(runs_dir)
    except BringupError as exc:
        print(exc, file=sys.stderr)
        return None
    return [NodeRecord(**n) for n in state["nodes"]], state["domain_id"]


def print_table(records: list[NodeRecord], domain_id: int) -> None:
    print(f"ROS_DOMAIN_ID={domain_id}")
    print(f"{'node':<30} {'pid':>8} {'state':<8} {'ready (s)':>9}")
    for rec in records:
        state = "running" if pid_alive(rec.pid) else "dead"
        ready = f"{rec.ready_s:.2f}" if rec.ready_s is not None else "-"
        print(f"{rec.name:<30} {rec.pid:>8} {state:<8} {ready:>9}")


def status(runs_dir: Path) -> int:
    """Print the table of the current stack; 1 if any node is dead, 2 if none is up."""
    stack = _current_stack(runs_dir)
    if stack is None:
        return 2
    records, domain_id = stack
    print_table(records, domain_id)
    dead = [r.name for r in records if not pid_alive(r.pid)]
    if dead:
        print(f"not running: {', '.join(dead)}", file=sys.stderr)
        return 1
    return 0


def down(runs_dir: Path) -> int:
    """SIGINT every node (recorder last, so bags close with everything), then SIGTERM."""
    stack = _current_stack(runs_dir)
    if stack is None:
        return 0
    records = stack[0]
    ordered = [r for r in records if r.name != "kr6_record"] + \
              [r for r in records if r.name == "kr6_record"]
    ok = True
    for rec in ordered:
        if pid_alive(rec.pid):
            stopped = stop_pid(rec.pid)
            ok &= stopped
            print(f"{rec.name:<30} {'stopped' if stopped else 'did not stop'}")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kr6", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_up = sub.add_parser("up", help="start the stack")
    p_up.add_argument("--only", help="comma-separated nodes to start (default: all)")
    p_up.add_argument("--domain", type=int, help="ROS_DOMAIN_ID (default: environment, "
                      "else a private leased id)")
    p_up.add_argument("--record", metavar="FILE", help="also record everything to FILE")
    p_up.add_argument("--foreground", action="store_true", help="stay attached; Ctrl-C stops")
    p_up.add_argument("--no-bridge", action="store_true",
                      help="leave foxglove_bridge (the live viewer connection) out")
    p_up.add_argument("--run-dir", type=Path, help="where logs and state go")
    p_up.add_argument("--timeout", type=float, default=READY_TIMEOUT_S)
    p_up.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                      help="a ROS parameter for one node, e.g. sim_robot:clock:=fast "
                      "(every robot's), robot2/sim_robot:clock:=fast (one robot's)")
    robots = p_up.add_mutually_exclusive_group()
    robots.add_argument("--namespace", help="start the robot's nodes in this namespace "
                        "(frames prefixed, placed in world)")
    robots.add_argument("--robots", type=int, metavar="N",
                        help="N robots in the namespaces robot1 .. robotN")
    p_up.add_argument("--spacing", type=float, default=DEFAULT_SPACING_M, metavar="M",
                      help=f"with --robots: distance between the bases along world's y "
                      f"axis (m, default {DEFAULT_SPACING_M:g})")
    for name in ("status", "down"):
        sub.add_parser(name)
    p_up.add_argument("--sim-time", choices=SIM_TIME_MODES,
                      help="simulated time: sim_robot's clock (fast, lock-step, or realtime "
                           "paced by --param sim_robot:real_time_factor:=F) publishes /clock "
                           "and every node takes use_sim_time")
    parser.add_argument("--runs-dir", type=Path, default=DEFAULT_RUNS_DIR)
    args = parser.parse_args(argv)
    if args.command == "up":
        names = list(STACK) if not args.only else [n.strip() for n in args.only.split(",")]
        if args.no_bridge:
            names = [n for n in names if n != "foxglove_bridge"]
        unknown = [n for n in names if n not in STACK]
        if unknown:
            parser.error(f"unknown node(s): {', '.join(unknown)} (known: {', '.join(STACK)})")
        run_dir = args.run_dir or args.runs_dir / time.strftime("%Y%m%d-%H%M%S-up")
        record = str(Path(args.record).resolve()) if args.record else None
        params: dict[str, list[str]] = {}
        for item in args.param:
            node, sep, assignment = item.partition(":")
            if not sep or ":=" not in assignment:
                parser.error(f"--param {item}: expected NODE:NAME:=VALUE")
            params.setdefault(node, []).append(assignment)
        namespaces = ["/"]
        if args.robots is not None:
            if args.robots < 1:
                parser.error(f"--robots must be at least 1, got {args.robots}")
            namespaces = [f"/robot{k}" for k in range(1, args.robots + 1)]
        elif args.namespace is not None:
            try:
                namespaces = [normalize_namespace(args.namespace)]
            except ValueError as exc:
                parser.error(str(exc))
        if args.sim_time and len(namespaces) > 1:
            parser.error("--sim-time with several robots: one /clock per domain needs one "
                         "simulation of them all (not supported yet)")
        return up(names, args.domain, record, run_dir, args.foreground, args.timeout, params,
                  namespaces, args.spacing, args.sim_time)
    if args.command == "status":
        return status(args.runs_dir)
    return down(args.runs_dir)


if __name__ == "__main__":
    sys.exit(main())
