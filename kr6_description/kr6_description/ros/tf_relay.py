"""robot_state_publisher's /joint_states -> /tf in C for every message that needs no
decision of Python (:mod:`kr6_description._tf_relay`), in step with the Python core."""

from __future__ import annotations

from typing import Any

from kr6_description._tf_relay import Relay
from kr6_description.robot_state import RobotStateCore


class TfRelay:
    """The C relay between a raw ``/joint_states`` subscription and the ``/tf``
    publisher (rclpy entities of one node), with ``core`` deciding every message the
    relay cannot publish by itself.

    :meth:`drain` publishes the /tf of each waiting joint state of the name order that
    ``core`` published last, due and finite, and returns the first other message (for
    ``core.tf_from_joint_state``, whose result the caller publishes), or None once none
    is waiting. Call it from the one thread that takes the subscription, while that
    thread holds the subscription's handle (``with subscription.handle:``).
    """

    def __init__(self, core: RobotStateCore, subscription: Any, publisher: Any) -> None:
        self._core = core
        self._publisher = publisher
        self._relay = Relay(subscription.handle.pointer, publisher.handle.pointer,
                            core.interval_ns, core.ignore_timestamp)
        self._order: Any = None
        #: /tf messages the relay published
        self.published = 0

    def drain(self) -> bytes | None:
        """Publish what the relay can; the first joint state it cannot, or None."""
        order, last_ns = self._core.native_order()
        if order is not None and order is not self._order:
            self._relay.set_order(*order.native_args())
            self._order = order
        with self._publisher.handle:
            published, last_ns, pending = self._relay.drain(last_ns)
        if published:
            self._core.native_published(order, published, last_ns)
            self.published += published
        return pending
