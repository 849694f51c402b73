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
    exits with status 2 and the reason on stderr. A stop (SIGINT, SIGTERM) ends it with
    status 0 and no traceback whenever it comes: while the node is built or the executor
    made too (rclpy shuts the context down first, so what was being created then fails).
    """
    rclpy.init(args=args)
    context = rclpy.get_default_context()
    node: Node | None = None
    executor: Executor | None = None
    try:
        # The executor first: made on a context a stop has already shut down, rclpy's
        # executor fails half-built and its __del__ prints a traceback.
        executor = make_executor()
        try:
            node = make_node()
        except (KeyError, ValueError) as exc:
            if not context.ok():
                return
            print(f"{make_node.__name__}: {exc}", file=sys.stderr)
            sys.exit(2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 -- re-raised unless the context was shut down
        if context.ok():
            raise
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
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
