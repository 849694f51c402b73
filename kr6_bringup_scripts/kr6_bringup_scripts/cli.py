"""Command-line clients for users without the ``ros2`` CLI: thin clients of the stack.

    ./kr6 fk q1 q2 q3 q4 q5 q6 [--link tool0]
    ./kr6 ik x y z qx qy qz qw [--all] [--link tool0] [--seed q1..q6]
    ./kr6 id q1..q6 [--velocity v1..v6] [--acceleration a1..a6] [--gravity gx gy gz]
    ./kr6 move ptp q1..q6 | ./kr6 move lin x y z qx qy qz qw | ./kr6 move pose x y z qx qy qz qw
    ./kr6 move program [FILE]   (default: the thesis's B7 milling program)
    ./kr6 topics [list] | ./kr6 topics echo TOPIC [--count N]

Joint values in rad, positions in m, quaternions xyzw, all in base_link. Every wait is
bounded (``--timeout``); exit code 0 on success, 1 on a service error, 2 on no answer.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from typing import Any

import rclpy
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.ros.client import ServiceTimeoutError, call_service, spin_until

DEFAULT_TIMEOUT_S = 5.0


class Session:
    """A short-lived client node with its own context and executor."""

    def __init__(self, name: str = "kr6_cli") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _floats(values: list[str], count: int, what: str) -> list[float]:
    if len(values) != count:
        raise SystemExit(f"kr6: {what} needs {count} numbers, got {len(values)}")
    try:
        return [float(v) for v in values]
    except ValueError as exc:
        raise SystemExit(f"kr6: {what}: {exc}") from None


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
        return 1
    return 0


def cmd_fk(s: Session, args: argparse.Namespace) -> int:
    from kr6_interfaces.srv import GetPositionFK
    req = GetPositionFK.Request(fk_link_names=args.link or [],
                                robot_state=_joint_state(_floats(args.q, 6, "fk")))
    res = call_service(s.executor, s.node.create_client(GetPositionFK, names.COMPUTE_FK), req,
                       args.timeout)
    for link, pose in zip(res.fk_link_names, res.pose_stamped):
        print(f"{link:<10} {_fmt_pose(pose.pose)}")
    return _check(res)


def cmd_ik(s: Session, args: argparse.Namespace) -> int:
    from geometry_msgs.msg import PoseStamped
    from kr6_interfaces.srv import GetPositionIK
    target = PoseStamped(pose=_pose(_floats(args.pose, 7, "ik")))
    target.header.frame_id = "base_link"
    req = GetPositionIK.Request(pose_stamped=target, ik_link_name=args.link or "",
                                include_out_of_limits=args.all)
    if args.seed:
        req.seed_state = _joint_state(_floats(args.seed, 6, "--seed"))
    res = call_service(s.executor, s.node.create_client(GetPositionIK, names.COMPUTE_IK), req,
                       args.timeout)
    rc = _check(res)
    if rc == 0:
        print("best: [" + ", ".join(f"{v:.6f}" for v in res.solution.position) + "] rad")
        for sol in (res.solutions if args.all else []):
            flag = "ok " if sol.within_limits else "OUT"
            print(f"  {flag} [{', '.join(f'{v:9.5f}' for v in sol.positions)}]  "
                  f"{sol.branch}  d={sol.distance_to_seed:.4f}")
    return rc


def cmd_id(s: Session, args: argparse.Namespace) -> int:
    from kr6_interfaces.srv import GetInverseDynamics
    req = GetInverseDynamics.Request(
        position=_floats(args.q, 6, "id"),
        velocity=_floats(args.velocity, 6, "--velocity") if args.velocity else [],
        acceleration=_floats(args.acceleration, 6, "--acceleration") if args.acceleration
        else [],
        gravity=_floats(args.gravity, 3, "--gravity") if args.gravity else [])
    res = call_service(s.executor, s.node.create_client(
        GetInverseDynamics, names.COMPUTE_INVERSE_DYNAMICS), req, args.timeout)
    rc = _check(res)
    if rc == 0:
        for label, values in (("effort", res.effort), ("gravity", res.gravity_effort),
                              ("coriolis", res.coriolis_effort),
                              ("friction", res.friction_effort)):
            print(f"{label:<9} [{', '.join(f'{v:10.4f}' for v in values)}] N*m")
    return rc


def cmd_move(s: Session, args: argparse.Namespace) -> int:
    from geometry_msgs.msg import PoseStamped
    from kr6_interfaces.action import ExecuteMotion
    from kr6_interfaces.msg import ErrorCodes, MotionSegment
    if args.kind == "program":
        from kr6_bringup_scripts.program_runner import run_program
        from kr6_kinematics.program import load_program
        program = load_program(args.values[0] if args.values else None)
        outcome = run_program(s.node, s.executor, program, args.motion_timeout)
        print(f"{program.name}: error_code {outcome.error_code}: {outcome.message}")
        return 0 if outcome.ok else 1
    if args.kind == "pose":
        pub = s.node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
        msg = PoseStamped(pose=_pose(_floats(args.values, 7, "move pose")))
        msg.header.frame_id = "base_link"
        if not spin_until(s.executor, lambda: pub.get_subscription_count() > 0, args.timeout):
            print(f"no subscriber on {names.GOAL_POSE}", file=sys.stderr)
            return 2
        pub.publish(msg)
        s.executor.spin_once(timeout_sec=0.1)
        print(f"published goal pose on {names.GOAL_POSE}")
        return 0
    seg = MotionSegment()
    if args.kind == "ptp":
        seg.type = MotionSegment.PTP
        seg.joint_target = _floats(args.values, 6, "move ptp")
    else:
        seg.type = MotionSegment.LIN
        seg.pose = _pose(_floats(args.values, 7, "move lin"))
    seg.velocity_scaling = seg.acceleration_scaling = args.scaling
    client = ActionClient(s.node, ExecuteMotion, names.EXECUTE_MOTION)
    if not spin_until(s.executor, client.server_is_ready, args.timeout):
        print(f"{names.EXECUTE_MOTION} not available", file=sys.stderr)
        return 2
    goal_future = client.send_goal_async(ExecuteMotion.Goal(segments=[seg]))
    if not spin_until(s.executor, goal_future.done, args.timeout):
        return 2
    handle = goal_future.result()
    if not handle.accepted:
        print("goal rejected", file=sys.stderr)
        return 1
    result_future = handle.get_result_async()
    if not spin_until(s.executor, result_future.done, args.motion_timeout):
        print("motion did not finish in time", file=sys.stderr)
        return 2
    result = result_future.result().result
    print(f"error_code {result.error_code.val}: {result.message}; duration "
          f"{result.duration:.3f} s, max path deviation {result.max_path_deviation * 1e3:.3f} mm")
    return 0 if result.error_code.val == ErrorCodes.SUCCESS else 1


def message_to_dict(msg: Any) -> Any:
    """A ROS message as plain Python data (for echo), without rosidl_runtime_py."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: message_to_dict(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "ndarray":
        return [message_to_dict(v) for v in msg]
    if hasattr(msg, "tolist"):
        return msg.tolist()
    return msg


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` → the Python message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def cmd_topics(s: Session, args: argparse.Namespace) -> int:
    s.executor.spin_once(timeout_sec=0.1)
    deadline = time.monotonic() + min(args.timeout, 1.0)
    while time.monotonic() < deadline:
        s.executor.spin_once(timeout_sec=0.05)
    topics = dict(s.node.get_topic_names_and_types())
    if args.action == "list":
        for topic, types in sorted(topics.items()):
            print(f"{topic:<32} {', '.join(types)}")
        return 0
    if args.topic not in topics:
        print(f"unknown topic {args.topic}", file=sys.stderr)
        return 1
    received: list[Any] = []
    latched = args.topic in (names.ROBOT_DESCRIPTION, names.TF_STATIC)
    s.node.create_subscription(message_class(topics[args.topic][0]), args.topic,
                               received.append, qos.LATCHED if latched else qos.STATE)
    spin_until(s.executor, lambda: len(received) >= args.count, args.timeout)
    for msg in received[:args.count]:
        print(message_to_dict(msg))
        print("---")
    return 0 if received else 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kr6", description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                        help="bounded wait for each answer (s)")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("fk", help="forward kinematics")
    p.add_argument("q", nargs="*", help="six joint positions (rad)")
    p.add_argument("--link", action="append", help="frame(s) to compute (default tool0)")
    p = sub.add_parser("ik", help="inverse kinematics")
    p.add_argument("pose", nargs="*", help="x y z qx qy qz qw (m, xyzw)")
    p.add_argument("--all", action="store_true", help="every solution, also out of limits")
    p.add_argument("--link", help="tool0 (default) or flange")
    p.add_argument("--seed", nargs=6, help="seed joint positions (rad)")
    p = sub.add_parser("id", help="inverse dynamics")
    p.add_argument("q", nargs="*")
    p.add_argument("--velocity", nargs=6)
    p.add_argument("--acceleration", nargs=6)
    p.add_argument("--gravity", nargs=3)
    p = sub.add_parser("move", help="move the robot (needs motion_server and sim_robot)")
    p.add_argument("kind", choices=["ptp", "lin", "pose", "program"])
    p.add_argument("values", nargs="*")
    p.add_argument("--scaling", type=float, default=0.5)
    p.add_argument("--motion-timeout", type=float, default=60.0)
    p = sub.add_parser("topics", help="list topics or echo one")
    p.add_argument("action", nargs="?", choices=["list", "echo"], default="list")
    p.add_argument("topic", nargs="?")
    p.add_argument("--count", type=int, default=1)
    return parser


COMMANDS = {"fk": cmd_fk, "ik": cmd_ik, "id": cmd_id, "move": cmd_move, "topics": cmd_topics}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "topics" and args.action == "echo" and not args.topic:
        raise SystemExit("kr6: topics echo needs a TOPIC")
    session = Session()
    try:
        return COMMANDS[args.command](session, args)
    except ServiceTimeoutError as exc:
        print(f"kr6: {exc} (is the stack up? ./kr6 up)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
