"""The Jazzy ``main()`` of every kr6 node, in one place."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node


def run_node(make_node: Callable[[], Node], args: list[str] | None = None,
             make_executor: Callable[[], Executor] = SingleThreadedExecutor) -> None:
    """init, build the node, spin until Ctrl-C / shutdown, then clean up.

    A node whose parameters are invalid (``KeyError``/``ValueError`` while it is built)
    exits with status 2 and the reason on stderr; Ctrl-C (SIGINT) while it is built ends
    it as a stop while it spins does (status 0, no traceback).
    """
    rclpy.init(args=args)
    try:
        node = make_node()
    except (KeyError, ValueError) as exc:
        print(f"{make_node.__name__}: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        rclpy.try_shutdown()
        return
    executor = make_executor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def steady_clock() -> Clock:
    """A clock that never follows ``/clock``: for bounded waits (discovery, start-up),
    which must end even when simulated time stands still (``use_sim_time``)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


async def node_sleep(node: Node, seconds: float, clock: Clock | None = None) -> None:
    """Wait ``seconds`` in a coroutine callback without blocking the node's
    (single-threaded) executor: a one-shot timer completes a Future.

    The seconds are the node's ROS time (simulated under ``use_sim_time``) unless
    ``clock`` is given (:func:`steady_clock` for a bounded wall-time wait).
    """
    from rclpy.task import Future
    done = Future()
    timer = node.create_timer(seconds, lambda: done.done() or done.set_result(None),
                              clock=clock)
    try:
        await done
    finally:
        node.destroy_timer(timer)
