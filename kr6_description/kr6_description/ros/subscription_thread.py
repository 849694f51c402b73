"""A raw subscription taken by a thread of its own, message by message, as it arrives.

The executor of rclpy 7.1.6 costs a wait-set rebuild and a Task per callback (see
``service_thread.py``): at 250 Hz that alone is a few per cent of a core, and a Python
callback per message tops out near 5,000 msgs/s. :class:`RawSubscriptionThread` keeps
the subscription out of the executor (:class:`NotForTheExecutor`) and waits on just it
and a wake-up guard condition; when woken it takes every waiting message as CDR bytes
(``raw=True``, no deserialisation) and hands each to the callback, in order. The node's
other entities stay with the executor spinning in the main thread. Its loop can be
replaced (:meth:`RawSubscriptionThread._loop`: robot_state_publisher's C relay waits,
takes and publishes most messages itself and hands the thread only the others).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions

from kr6_description.ros.service_thread import WAIT_SLICE_S, WaitThread

#: Callback errors logged in full before only every 1000th is.
LOGGED_ERRORS = 5


class RawSubscriptionThread(WaitThread):
    """``callback(data: bytes)`` for every message of ``topic``, from a dedicated thread."""

    def __init__(self, node: Node, msg_type: Any, topic: str,
                 callback: Callable[[bytes], None], qos_profile: QoSProfile,
                 name: str = "subscription",
                 qos_overriding_options: QoSOverridingOptions | None = None,
                 min_period_s: float = 0.0) -> None:
        super().__init__(node, name)
        self._min_period_s = min_period_s
        self._stopped = threading.Event()
        self._callback = callback
        self.subscription = node.create_subscription(
            msg_type, topic, _never_called, qos_profile, callback_group=self._group, raw=True,
            qos_overriding_options=qos_overriding_options)
        self.errors = 0

    def take_message(self) -> bytes | None:
        """The next waiting message as CDR bytes (rclpy), or None."""
        taken = self.subscription.handle.take_message(self.subscription.msg_type, True)
        return None if taken is None else taken[0]

    def stop(self) -> None:
        """Stop the thread (bounded wait); the subscription stays until the node goes."""
        self._stopped.set()             # ends a wait for the minimum period at once
        super().stop()

    def close(self) -> None:
        """Stop the thread, then destroy the subscription and the wake-up condition (the
        node stays); a subscription that is not needed for a while costs its DDS reader
        nothing more."""
        self.stop()
        self._node.destroy_subscription(self.subscription)
        self._node.destroy_guard_condition(self._wake)

    def _run(self) -> None:
        context = self._node.context
        try:
            with self.subscription.handle, self._wake.handle, context.handle:
                self._loop(context)
        except InvalidHandle:            # the node is being destroyed
            return
        except Exception as exc:         # noqa: BLE001 -- e.g. the context shut down mid-wait
            if self._running and context.ok():
                self._node.get_logger().error(f"{self.subscription.topic_name}: "
                                              f"wait failed: {exc!r}")

    def _loop(self, context: Any) -> None:
        """While running: wait for messages (or the wake-up guard), hand every waiting
        one to the callback, then wait out the minimum period from the wake-up."""
        handle, wake = self.subscription.handle, self._wake.handle
        timeout_ns = int(WAIT_SLICE_S * 1e9)
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        period, stopped = self._min_period_s, self._stopped
        while self._running and context.ok():
            wait_set.clear_entities()
            wait_set.add_subscription(handle)
            wait_set.add_guard_condition(wake)
            wait_set.wait(timeout_ns)
            if not wait_set.is_ready("subscription", 0):
                continue
            woken = time.monotonic()
            self._take_all()
            if period > 0.0:
                stopped.wait(period - (time.monotonic() - woken))

    def _take_all(self) -> None:
        """Every waiting message to the callback, in order."""
        while self._running:
            try:
                data = self.take_message()
            except InvalidHandle:
                raise
            except Exception as exc:    # noqa: BLE001 -- e.g. an rcl error
                self._failed(f"take failed: {exc!r}")
                return
            if data is None:
                return
            self._handle(data)

    def _handle(self, data: bytes) -> None:
        try:
            self._callback(data)
        except Exception as exc:         # noqa: BLE001 -- a message must never kill the thread
            if not self._node.context.ok():      # shutting down: publishing fails
                self._running = False
                return
            self._failed(f"message failed: {exc!r}")

    def _failed(self, what: str) -> None:
        self.errors += 1
        if self.errors <= LOGGED_ERRORS or self.errors % 1000 == 0:
            self._node.get_logger().error(f"{self.subscription.topic_name}: {what} "
                                          f"({self.errors} errors)")


def _never_called(msg: Any) -> None:
    """Callback of the subscription (the executor never runs it)."""
