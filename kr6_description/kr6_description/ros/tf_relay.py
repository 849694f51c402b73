"""robot_state_publisher's /joint_states -> /tf in C for every message that needs no
decision of Python (:mod:`kr6_description._rcl_io`), in step with the Python core."""

from __future__ import annotations

from typing import Any, Callable

from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from kr6_description._rcl_io import RUN_NO_READER, RUN_PENDING, Relay
from kr6_description.robot_state import RobotStateCore
from kr6_description.ros.service_thread import WAIT_SLICE_S
from kr6_description.ros.subscription_thread import RawSubscriptionThread


class TfRelay:
    """The C relay between a raw ``/joint_states`` subscription and the ``/tf``
    publisher (rclpy entities of one node), with ``core`` deciding every message the
    relay cannot publish by itself.

    :meth:`run` waits, then publishes the /tf of each waiting joint state of the name
    order that ``core`` published last, due and finite, and returns with the first other
    message (for ``core.tf_from_joint_state``, whose result the caller publishes). Call
    it from the one thread that takes the subscription, while that thread holds the
    subscription's handle (``with subscription.handle:``).
    """

    def __init__(self, core: RobotStateCore, subscription: Any, publisher: Any) -> None:
        self._core = core
        self._publisher = publisher
        self._relay = Relay(subscription.handle.pointer, publisher.handle.pointer,
                            core.interval_ns, core.ignore_timestamp)
        self._order: Any = None
        #: /tf messages the relay published
        self.published = 0

    def run(self, wait_set: Any, guard: Any, min_period_ns: int,
            timeout_ns: int) -> tuple[int, bytes | None]:
        """Wait (rclpy ``WaitSet`` of one subscription and one guard condition; at most
        ``timeout_ns``), publish, wait out ``min_period_ns`` from each wake-up, until
        Python is needed: (``RUN_*`` status, the pending joint state or None)."""
        order, last_ns = self._sync()
        with self._publisher.handle:
            status, published, last_ns, pending = self._relay.run(
                wait_set.pointer, guard.pointer, last_ns, min_period_ns, timeout_ns)
        self._account(order, published, last_ns)
        return status, pending

    def _sync(self) -> tuple[Any, int | None]:
        order, last_ns = self._core.native_order()
        if order is not None and order is not self._order:
            self._relay.set_order(*order.native_args())
            self._order = order
        return order, last_ns

    def _account(self, order: Any, published: int, last_ns: int | None) -> None:
        if published:
            self._core.native_published(order, published, last_ns)
            self.published += published


class TfRelayThread(RawSubscriptionThread):
    """robot_state_publisher's ``/joint_states`` thread with its loop in C
    (:meth:`TfRelay.run`): Python runs only for a joint state the relay hands over
    (``callback``), for joint states while ``/tf`` has no reader (``callback`` too: the
    node counts them), to stop, and every ``WAIT_SLICE_S`` to check the context."""

    def __init__(self, node: Node, core: RobotStateCore, publisher: Any, topic: str,
                 callback: Callable[[bytes], None], qos_profile: QoSProfile,
                 name: str = "joint-states",
                 qos_overriding_options: QoSOverridingOptions | None = None,
                 min_period_s: float = 0.0) -> None:
        super().__init__(node, JointState, topic, callback, qos_profile, name,
                         qos_overriding_options, min_period_s)
        self.relay = TfRelay(core, self.subscription, publisher)

    def _loop(self, context: Any) -> None:
        period_ns, timeout_ns = int(self._min_period_s * 1e9), int(WAIT_SLICE_S * 1e9)
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        with wait_set:
            while self._running and context.ok():
                try:
                    status, pending = self.relay.run(wait_set, self._wake.handle, period_ns,
                                                     timeout_ns)
                except InvalidHandle:
                    raise
                except Exception as exc:    # noqa: BLE001 -- e.g. an rcl error: logged, retried
                    self._failed(f"relay failed: {exc!r}")
                    self._stopped.wait(WAIT_SLICE_S)
                    continue
                if status == RUN_PENDING:
                    self._handle(pending)
                elif status == RUN_NO_READER:
                    self._take_all()
