"""Command-line clients for users without the ``ros2`` CLI: thin clients of the stack.

    ./kr6 fk q1 q2 q3 q4 q5 q6 [--link tool0]
    ./kr6 ik x y z qx qy qz qw [--all] [--link tool0] [--seed q1..q6]
    ./kr6 id q1..q6 [--velocity v1..v6] [--acceleration a1..a6] [--gravity gx gy gz]
    ./kr6 move ptp q1..q6 | ./kr6 move lin x y z qx qy qz qw | ./kr6 move pose x y z qx qy qz qw
    ./kr6 move program [FILE]   (default: the thesis's B7 milling program)
    ./kr6 topics [list] | ./kr6 topics echo TOPIC [--count N]
    ./kr6 control list_controllers | list_hardware_interfaces
    ./kr6 control switch_controllers [--activate NAME ...] [--deactivate NAME ...] [--strict]

Joint values in rad, positions in m, quaternions xyzw, all in base_link. ``--namespace
robot1`` talks to the robot in ``/robot1`` (its base_link is ``robot1/base_link``;
``topics`` lists that robot's topics and takes topic names relative to it). Options go
before or after the subcommand (``./kr6 fk 0 0 0 0 0 0 --timeout 1``). Every wait is
bounded by ``--timeout`` (default 5 s: a dead or absent server is reported within it).
Exit codes: 0 success, 1 the stack answered with an error, 2 usage error (nothing was
sent), 3 no answer within the timeout, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from rclpy.node import Node, NodeNameNonExistentError

from kr6_bringup_scripts.bag.definitions import message_class
from kr6_bringup_scripts.program_runner import ProgramOutcome, run_goal, run_program
from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.ros.client import ClientSession, ServiceTimeoutError
from kr6_description.ros.names import normalize_namespace

DEFAULT_TIMEOUT_S = 5.0
#: ``./kr6 topics``: the topic and node lists count as discovered once unchanged this long.
DISCOVERY_SETTLE_S = 1.5
#: ``./kr6 topics`` (list): and not before this long after its start: one SPDP announcement
#: period of Fast DDS (3 s, ``leaseDuration_announcementperiod``) plus the settle time. A
#: new participant's first exchange with a running one is missed now and then, and the
#: next announcement finds it; measured here: the last node of a running stack was seen
#: 0.2 s after the client started in half of 44 runs, 1.1-3.6 s in the others, with and
#: without a CPU hog (a 1.5 s settle alone listed one node of three in 3 runs of 15).
DISCOVERY_ROUND_S = 4.5

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_NO_ANSWER, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class UsageError(ValueError):
    """The command line is malformed (exit code :data:`EXIT_USAGE`); nothing was sent."""


def _floats(values: list[str], count: int, what: str) -> list[float]:
    if len(values) != count:
        raise UsageError(f"{what} needs {count} numbers, got {len(values)}")
    try:
        return [float(v) for v in values]
    except ValueError as exc:
        raise UsageError(f"{what}: {exc}") from None


def _joint_state(q: list[float]):
    from sensor_msgs.msg import JointState
    return JointState(name=list(default_model().joint_names), position=q)


def _pose(xyz_q: list[float]):
    from geometry_msgs.msg import Pose
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = xyz_q[:3]
    (pose.orientation.x, pose.orientation.y, pose.orientation.z,
     pose.orientation.w) = xyz_q[3:]
    return pose


def _fmt_pose(pose) -> str:
    p, o = pose.position, pose.orientation
    return (f"position [{p.x:.6f}, {p.y:.6f}, {p.z:.6f}] m  "
            f"orientation xyzw [{o.x:.6f}, {o.y:.6f}, {o.z:.6f}, {o.w:.6f}]")


def _check(response) -> int:
    from kr6_interfaces.msg import ErrorCodes
    if response.error_code.val != ErrorCodes.SUCCESS:
        print(f"error {response.error_code.val}: {response.message}", file=sys.stderr)
        return EXIT_ERROR
    if response.message:
        print(f"note: {response.message}", file=sys.stderr)
    return EXIT_OK


def _base_frame(args: argparse.Namespace) -> str:
    """base_link of the robot in ``--namespace`` as tf names it (``robot1/base_link``)."""
    return names.frame_prefix(args.namespace) + default_model().base_frame


def cmd_fk(s: ClientSession, args: argparse.Namespace) -> int:
    from kr6_interfaces.srv import GetPositionFK
    req = GetPositionFK.Request(fk_link_names=args.link or [],
                                robot_state=_joint_state(_floats(args.q, 6, "fk")))
    res = s.call(s.client(GetPositionFK, names.COMPUTE_FK), req, args.timeout)
    for link, pose in zip(res.fk_link_names, res.pose_stamped):
        print(f"{link:<10} {_fmt_pose(pose.pose)}")
    return _check(res)


def cmd_ik(s: ClientSession, args: argparse.Namespace) -> int:
    from geometry_msgs.msg import PoseStamped
    from kr6_interfaces.srv import GetPositionIK
    target = PoseStamped(pose=_pose(_floats(args.pose, 7, "ik")))
    target.header.frame_id = _base_frame(args)
    req = GetPositionIK.Request(pose_stamped=target, ik_link_name=args.link or "",
                                include_out_of_limits=args.all)
    if args.seed:
        req.seed_state = _joint_state(_floats(args.seed, 6, "--seed"))
    res = s.call(s.client(GetPositionIK, names.COMPUTE_IK), req, args.timeout)
    rc = _check(res)
    if rc == 0:
        print("best: [" + ", ".join(f"{v:.6f}" for v in res.solution.position) + "] rad")
        for sol in (res.solutions if args.all else []):
            flag = "ok " if sol.within_limits else "OUT"
            print(f"  {flag} [{', '.join(f'{v:9.5f}' for v in sol.positions)}]  "
                  f"{sol.branch}  d={sol.distance_to_seed:.4f}")
    return rc


def cmd_id(s: ClientSession, args: argparse.Namespace) -> int:
    from kr6_interfaces.srv import GetInverseDynamics
    req = GetInverseDynamics.Request(
        position=_floats(args.q, 6, "id"),
        velocity=_floats(args.velocity, 6, "--velocity") if args.velocity else [],
        acceleration=_floats(args.acceleration, 6, "--acceleration") if args.acceleration
        else [],
        gravity=_floats(args.gravity, 3, "--gravity") if args.gravity else [])
    res = s.call(s.client(GetInverseDynamics, names.COMPUTE_INVERSE_DYNAMICS), req,
                 args.timeout)
    rc = _check(res)
    if rc == 0:
        for label, values in (("effort", res.effort), ("gravity", res.gravity_effort),
                              ("coriolis", res.coriolis_effort),
                              ("friction", res.friction_effort)):
            print(f"{label:<9} [{', '.join(f'{v:10.4f}' for v in values)}] N*m")
    return rc


def _motion_exit_code(outcome: ProgramOutcome) -> int:
    from kr6_interfaces.msg import ErrorCodes
    if outcome.error_code == ErrorCodes.TIMED_OUT:
        return EXIT_NO_ANSWER
    return EXIT_OK if outcome.ok else EXIT_ERROR


def cmd_move(s: ClientSession, args: argparse.Namespace) -> int:
    from geometry_msgs.msg import PoseStamped
    from kr6_interfaces.action import ExecuteMotion
    from kr6_interfaces.msg import MotionSegment
    if args.kind == "program":
        from kr6_kinematics.program import ProgramError, load_program
        try:
            program = load_program(args.values[0] if args.values else None)
        except ProgramError as exc:
            raise UsageError(f"move program: {exc}") from None
        outcome = run_program(s.node, s.executor, program, args.motion_timeout)
        print(f"{program.name}: error_code {outcome.error_code}: {outcome.message}")
        return _motion_exit_code(outcome)
    if args.kind == "pose":
        pub = s.node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
        msg = PoseStamped(pose=_pose(_floats(args.values, 7, "move pose")))
        msg.header.frame_id = _base_frame(args)
        if not s.spin_until(lambda: pub.get_subscription_count() > 0, args.timeout):
            print(f"no subscriber on {pub.topic_name}", file=sys.stderr)
            return EXIT_NO_ANSWER
        pub.publish(msg)
        s.executor.spin_once(timeout_sec=0.1)
        print(f"published goal pose on {pub.topic_name}")
        return EXIT_OK
    seg = MotionSegment()
    if args.kind == "ptp":
        seg.type = MotionSegment.PTP
        seg.joint_target = _floats(args.values, 6, "move ptp")
    else:
        seg.type = MotionSegment.LIN
        seg.pose = _pose(_floats(args.values, 7, "move lin"))
    seg.velocity_scaling = seg.acceleration_scaling = args.scaling
    outcome = run_goal(s.node, s.executor, ExecuteMotion.Goal(segments=[seg]),
                       args.motion_timeout, args.timeout)
    print(f"error_code {outcome.error_code}: {outcome.message}; duration "
          f"{outcome.duration:.3f} s, max path deviation "
          f"{outcome.max_path_deviation * 1e3:.3f} mm",
          file=sys.stdout if outcome.ok else sys.stderr)
    return _motion_exit_code(outcome)


def message_to_dict(msg: Any) -> Any:
    """A ROS message as plain Python data (for echo), without rosidl_runtime_py."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: message_to_dict(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "ndarray":
        return [message_to_dict(v) for v in msg]
    if hasattr(msg, "tolist"):
        return msg.tolist()
    return msg


def _has_endpoints(node: Node, name: str, namespace: str) -> bool:
    """True once the endpoints of node ``name`` are discovered (its /rosout publisher)."""
    try:
        publishers = node.get_publisher_names_and_types_by_node(name, namespace)
    except NodeNameNonExistentError:     # gone between the two graph queries
        return False
    return any(topic == "/rosout" for topic, _ in publishers)


def discover_topics(s: ClientSession, timeout_s: float,
                    settle_s: float = DISCOVERY_SETTLE_S,
                    wanted: str | None = None,
                    round_s: float = DISCOVERY_ROUND_S) -> dict[str, list[str]] | None:
    """Topic name -> types once discovery has settled; None if no other node is seen
    within ``timeout_s``.

    Settled: other nodes are seen, each with its endpoints (its ``/rosout`` publisher
    at least), and neither the node list nor the topic list has changed for
    ``settle_s`` (discovery of a running stack takes 0.1-3.6 s), or for as long as the
    lists kept changing after the first node was seen, if longer (a loaded host
    announces endpoints over seconds); with ``wanted``, not before that topic is seen
    either (a starved node announces its publishers after its /rosout); without it, not
    before ``round_s`` after the start (:data:`DISCOVERY_ROUND_S`); bounded by
    ``timeout_s``.
    """
    own = (s.node.get_name(), s.node.get_namespace())
    started = time.monotonic()
    deadline = started + timeout_s
    seen: tuple = ()
    changed = time.monotonic()
    first_seen: float | None = None
    while True:
        others = sorted(n for n in s.node.get_node_names_and_namespaces() if n != own)
        topics = tuple(sorted((t, tuple(types)) for t, types in
                              s.node.get_topic_names_and_types()))
        now = time.monotonic()
        if others and first_seen is None:
            first_seen = now
        if (others, topics) != seen:
            seen, changed = (others, topics), now
        complete = bool(others) and all(_has_endpoints(s.node, name, ns)
                                        for name, ns in others) and (
            now - started >= round_s if wanted is None
            else any(t == wanted for t, _ in topics))
        if complete and now - changed >= max(settle_s, changed - first_seen):
            return {t: list(types) for t, types in topics}
        if now >= deadline:
            return {t: list(types) for t, types in topics} if others else None
        s.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - now)))


def cmd_topics(s: ClientSession, args: argparse.Namespace) -> int:
    wanted = None if args.action == "list" else names.resolve(args.topic, args.namespace)
    topics = discover_topics(s, args.timeout, wanted=wanted)
    if topics is None:
        print(f"kr6: no other node seen within {args.timeout:.1f} s (is the stack up? "
              f"./kr6 up)", file=sys.stderr)
        return EXIT_NO_ANSWER
    if args.action == "list":
        inside = f"{args.namespace.rstrip('/')}/"
        for topic, types in sorted(topics.items()):
            if topic.startswith(inside) or topic in (names.TF, names.TF_STATIC, names.CLOCK):
                print(f"{topic:<32} {', '.join(types)}")
        return EXIT_OK
    topic = wanted
    if topic not in topics:
        print(f"unknown topic {topic} (not seen within {args.timeout:.1f} s)",
              file=sys.stderr)
        return EXIT_NO_ANSWER
    received: list[Any] = []
    latched = names.split(topic, (names.ROBOT_DESCRIPTION, names.TF_STATIC)) is not None
    s.node.create_subscription(message_class(topics[topic][0]), topic,
                               received.append, qos.LATCHED if latched else qos.STATE)
    s.spin_until(lambda: len(received) >= args.count, args.timeout)
    for msg in received[:args.count]:
        print(message_to_dict(msg))
        print("---")
    return EXIT_OK if received else EXIT_NO_ANSWER


def cmd_control(s: ClientSession, args: argparse.Namespace) -> int:
    """What ``ros2 control`` (ros2controlcli) does with these verbs, against sim_robot's
    controller_manager services."""
    from controller_manager_msgs.srv import (ListControllers, ListHardwareInterfaces,
                                             SwitchController)
    if args.verb == "list_controllers":
        client = s.node.create_client(ListControllers, names.CM_LIST_CONTROLLERS,
                                      qos_profile=qos.SERVICES)
        for c in s.call(client, ListControllers.Request(), args.timeout).controller:
            print(f"{c.name:<30} {c.type:<55} {c.state}")
        return EXIT_OK
    if args.verb == "list_hardware_interfaces":
        client = s.node.create_client(ListHardwareInterfaces, names.CM_LIST_HARDWARE_INTERFACES,
                                      qos_profile=qos.SERVICES)
        res = s.call(client, ListHardwareInterfaces.Request(), args.timeout)
        print("command interfaces")
        for i in res.command_interfaces:
            print(f"\t{i.name} [{'available' if i.is_available else 'unavailable'}] "
                  f"[{'claimed' if i.is_claimed else 'unclaimed'}]")
        print("state interfaces")
        for i in res.state_interfaces:
            print(f"\t{i.name}")
        return EXIT_OK
    if not args.activate and not args.deactivate:
        raise UsageError("switch_controllers needs --activate or --deactivate")
    client = s.node.create_client(SwitchController, names.CM_SWITCH_CONTROLLER,
                                  qos_profile=qos.SERVICES)
    request = SwitchController.Request(
        activate_controllers=args.activate or [], deactivate_controllers=args.deactivate or [],
        strictness=SwitchController.Request.STRICT if args.strict
        else SwitchController.Request.BEST_EFFORT)
    # A switch is not idempotent: an empty one first (a no-op upstream too, retried until
    # both directions are matched), then the switch itself once.
    started = time.monotonic()
    s.call(client, SwitchController.Request(), args.timeout)
    res = s.call(client, request, max(0.1, args.timeout - (time.monotonic() - started)),
                 attempts=1)
    if not res.ok:
        print(f"Error switching controllers: {res.message.strip()}", file=sys.stderr)
        return EXIT_ERROR
    print("Successfully switched controllers")
    if res.message:
        print(f"note: {res.message}", file=sys.stderr)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The parser; ``--timeout`` is accepted before and after the subcommand."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--timeout", type=float, default=argparse.SUPPRESS,
                        help=f"bound of every wait (s, default {DEFAULT_TIMEOUT_S:g})")
    common.add_argument("--namespace", default=argparse.SUPPRESS, metavar="NS",
                        help="the robot in namespace NS (./kr6 up --robots N: robot1 .. "
                        "robotN); poses in its base_link; default: the root namespace")
    parser = argparse.ArgumentParser(prog="kr6", description=__doc__.splitlines()[0],
                                     parents=[common])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("fk", help="forward kinematics", parents=[common])
    p.add_argument("q", nargs="*", help="six joint positions (rad)")
    p.add_argument("--link", action="append", help="frame(s) to compute (default tool0)")
    p = sub.add_parser("ik", help="inverse kinematics", parents=[common])
    p.add_argument("pose", nargs="*", help="x y z qx qy qz qw (m, xyzw)")
    p.add_argument("--all", action="store_true", help="every solution, also out of limits")
    p.add_argument("--link", help="tool0 (default) or flange")
    p.add_argument("--seed", nargs=6, help="seed joint positions (rad)")
    p = sub.add_parser("id", help="inverse dynamics", parents=[common])
    p.add_argument("q", nargs="*")
    p.add_argument("--velocity", nargs=6)
    p.add_argument("--acceleration", nargs=6)
    p.add_argument("--gravity", nargs=3)
    p = sub.add_parser("move", help="move the robot (needs motion_server and sim_robot)",
                       parents=[common])
    p.add_argument("kind", choices=["ptp", "lin", "pose", "program"])
    p.add_argument("values", nargs="*")
    p.add_argument("--scaling", type=float, default=0.5)
    p.add_argument("--motion-timeout", type=float, default=60.0)
    p = sub.add_parser("topics", help="list topics or echo one", parents=[common])
    p.add_argument("action", nargs="?", choices=["list", "echo"], default="list")
    p.add_argument("topic", nargs="?")
    p.add_argument("--count", type=int, default=1)
    p = sub.add_parser("control", help="sim_robot's controller_manager (as ros2 control)",
                       parents=[common])
    p.add_argument("verb", choices=["list_controllers", "list_hardware_interfaces",
                                    "switch_controllers"])
    p.add_argument("--activate", nargs="+", metavar="NAME")
    p.add_argument("--deactivate", nargs="+", metavar="NAME")
    p.add_argument("--strict", action="store_true",
                   help="all or nothing (default: best effort)")
    return parser


COMMANDS = {"fk": cmd_fk, "ik": cmd_ik, "id": cmd_id, "move": cmd_move, "topics": cmd_topics,
            "control": cmd_control}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line; a malformed one exits with :data:`EXIT_USAGE` (argparse's 2)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "timeout"):
        args.timeout = DEFAULT_TIMEOUT_S
    if not args.timeout > 0:
        parser.error(f"--timeout must be > 0 s, got {args.timeout}")
    try:
        args.namespace = normalize_namespace(getattr(args, "namespace", "/"))
    except ValueError as exc:
        parser.error(str(exc))
    if args.command == "topics" and args.action == "echo" and not args.topic:
        parser.error("topics echo needs a TOPIC")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    session = ClientSession("kr6_cli", namespace=args.namespace)
    try:
        return COMMANDS[args.command](session, args)
    except UsageError as exc:
        print(f"kr6: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ServiceTimeoutError as exc:
        print(f"kr6: {exc} (is the stack up? ./kr6 up)", file=sys.stderr)
        return EXIT_NO_ANSWER
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
