"""Send a RAPID-like program (``kr6_kinematics.program``) through /kr6/execute_motion.

    ./kr6 exec -- python -m kr6_bringup_scripts.program_runner [PROGRAM.yaml]

Every segment names the program's tool (``MotionSegment.tool``), so any motion_server
runs it, whatever its default tool. The program starts with a PTP to its start joints.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from rclpy.action import ActionClient
from rclpy.executors import Executor
from rclpy.node import Node

from kr6_description.ros import names
from kr6_description.ros.client import ClientSession, spin_until
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import ErrorCodes
from kr6_kinematics.motion_msgs import segment_to_msg
from kr6_kinematics.motion_types import MotionSegment
from kr6_kinematics.program import Program, ProgramError, load_program

SERVER_TIMEOUT_S = 20.0
RESULT_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class ProgramOutcome:
    """What the motion server reported for a program."""

    segments: int
    error_code: int
    message: str
    duration: float
    max_path_deviation: float
    feedback_count: int
    max_deviation_on_path: float = 0.0
    max_blend_excess: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error_code == ErrorCodes.SUCCESS


def program_goal(program: Program) -> ExecuteMotion.Goal:
    """The goal: a PTP to the start joints, then every step, each naming the program's tool."""
    segments = [MotionSegment.ptp(joint_target=program.start_joints), *program.segments]
    return ExecuteMotion.Goal(segments=[segment_to_msg(s, program.tool) for s in segments])


def run_goal(node: Node, executor: Executor, goal: ExecuteMotion.Goal,
             result_timeout_s: float = RESULT_TIMEOUT_S,
             server_timeout_s: float = SERVER_TIMEOUT_S) -> ProgramOutcome:
    """Send ``goal`` to /kr6/execute_motion (of the node's namespace) and wait (bounded)
    for its result.

    ``server_timeout_s`` bounds the wait for the server and for the goal's acceptance
    (TIMED_OUT when either does not come; FAILURE when the goal is rejected),
    ``result_timeout_s`` the motion itself (TIMED_OUT).
    """
    client = ActionClient(node, ExecuteMotion, names.EXECUTE_MOTION)
    action = names.resolve(names.EXECUTE_MOTION, node.get_namespace())
    count = len(goal.segments)
    try:
        if not spin_until(executor, client.server_is_ready, server_timeout_s):
            return ProgramOutcome(count, ErrorCodes.TIMED_OUT,
                                  f"{action} not available", 0.0, 0.0, 0)
        feedback: list = []
        sent = client.send_goal_async(goal, feedback_callback=feedback.append)
        if not spin_until(executor, sent.done, server_timeout_s):
            return ProgramOutcome(count, ErrorCodes.TIMED_OUT,
                                  f"{action}: no answer to the goal", 0.0, 0.0, 0)
        if not sent.result().accepted:
            return ProgramOutcome(count, ErrorCodes.FAILURE, "goal not accepted", 0.0, 0.0, 0)
        result_future = sent.result().get_result_async()
        if not spin_until(executor, result_future.done, result_timeout_s):
            return ProgramOutcome(count, ErrorCodes.TIMED_OUT,
                                  f"no result within {result_timeout_s:.0f} s", 0.0, 0.0,
                                  len(feedback))
        result = result_future.result().result
        return ProgramOutcome(count, result.error_code.val, result.message,
                              result.duration, result.max_path_deviation, len(feedback),
                              result.max_deviation_on_path, result.max_blend_excess)
    finally:
        client.destroy()


def run_program(node: Node, executor: Executor, program: Program,
                result_timeout_s: float = RESULT_TIMEOUT_S) -> ProgramOutcome:
    """Send the program (:func:`program_goal`) and wait (bounded) for its result."""
    return run_goal(node, executor, program_goal(program), result_timeout_s)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("program", nargs="?", help="program file (default: thesis B7)")
    args = parser.parse_args(argv)
    try:
        program = load_program(args.program)
    except ProgramError as exc:
        print(f"program: {exc}", file=sys.stderr)
        return 1
    with ClientSession("kr6_program_runner") as session:
        outcome = run_program(session.node, session.executor, program)
    print(f"{program.name}: {outcome.message} (error_code {outcome.error_code}, "
          f"{outcome.duration:.2f} s, max path deviation "
          f"{outcome.max_path_deviation * 1e3:.3f} mm)")
    return 0 if outcome.ok else 1


if __name__ == "__main__":
    sys.exit(main())
