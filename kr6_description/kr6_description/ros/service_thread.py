"""Latency-critical services answered from a thread of their own, with a lean wait loop.

rclpy 7.1.6's executor rebuilds its wait set from every entity of the node and wraps
each callback in a Task on every request: on this host that is most of an empty
service's 0.3-0.4 ms round trip. :class:`ServiceThread` keeps the services it owns out
of the executor (their callback group never lets the executor run them) and serves
them itself: one wait set of just those services and a wake-up guard condition, then
take request -> callback -> send response, nothing else, until the queue is empty
(at most :data:`BATCH` requests of one service per wake, so none starves the others).
A service may instead be taken and answered by a native function (``native(address of
its rcl_service_t, callback) -> bool``, False when no request was waiting; e.g.
:func:`kr6_kinematics._moveit_io.serve_ik`), which converts the request and the
response itself and calls the callback with whatever it defines.
Services get :data:`kr6_description.ros.qos.SERVICES` by default: a request queue deep
enough for a burst of 1,000 requests in flight from one client. The node's other entities
(parameter services, timers, subscriptions) stay with the executor, which keeps
spinning in the main thread; ``rcl_wait`` releases the GIL, so the two never block
each other. Callbacks are plain ``(request, response) -> response`` functions, as
for ``Node.create_service``; one that raises is logged and answered with the
default response, so a request never kills the thread.

The loop uses ``rclpy.impl.implementation_singleton.rclpy_implementation`` (the
module rclpy's own executor waits with), pinned with rclpy 7.1.6 in requirements.txt.
"""

from __future__ import annotations

import threading
from contextlib import ExitStack
from typing import Any, Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.service import Service

from kr6_description._rcl_io import take_all
from kr6_description.ros import qos

#: Longest single wait (s): how late the thread notices a shutdown without its guard.
WAIT_SLICE_S = 0.5
JOIN_TIMEOUT_S = 2.0
#: Most requests of one service taken per wake before the others get their turn.
BATCH = 64
#: A native take-and-answer: (address of the rcl_service_t, callback) -> took a request.
Native = Callable[[int, Callable[..., Any]], bool]


class NotForTheExecutor(CallbackGroup):
    """A callback group whose entities the executor neither waits on nor runs (their
    owner takes their data itself: this thread, the recorder's drain thread)."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


def take_waiting(subscription: Any, limit: int = 100_000) -> list[bytes]:
    """Every message waiting in a raw subscription of a :class:`NotForTheExecutor` group.

    CDR bytes each, oldest first, at most ``limit``; the owner polls when it needs the
    data instead of the executor waking for every message. Taken in C
    (:func:`kr6_description._rcl_io.take_all`: rclpy's take of two empty topics was a
    quarter of sim_robot's idle physics thread).
    """
    handle = subscription.handle
    with handle:
        return take_all(handle.pointer, limit)


class WaitThread:
    """A thread of ``node`` waiting on entities of its own (a :class:`NotForTheExecutor`
    group, :attr:`_group`) and the wake-up guard condition :attr:`_wake`; subclasses
    create their entities in that group and implement :meth:`_run`, which runs while
    :attr:`_running` holds."""

    def __init__(self, node: Node, name: str) -> None:
        self._node = node
        self._group = NotForTheExecutor()
        self._wake = node.create_guard_condition(lambda: None, callback_group=self._group)
        self._running = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread.is_alive()

    def start(self) -> None:
        self._running = True
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (bounded wait); its entities stay until the node is destroyed."""
        if not self._running:
            return
        self._running = False
        try:
            self._wake.trigger()
        except InvalidHandle:
            pass
        if self._thread.is_alive():
            self._thread.join(timeout=JOIN_TIMEOUT_S)

    def _run(self) -> None:
        raise NotImplementedError


class ServiceThread(WaitThread):
    """Services of ``node`` served by a dedicated thread (create them, then :meth:`start`)."""

    def __init__(self, node: Node, name: str = "services") -> None:
        super().__init__(node, name)
        self._services: list[tuple[Service, Callable[..., Any], Native | None]] = []

    def create_service(self, srv_type: Any, srv_name: str,
                       callback: Callable[..., Any],
                       qos_profile: QoSProfile = qos.SERVICES,
                       native: Native | None = None) -> Service:
        """Like ``Node.create_service``; served by this thread once started (by
        ``native(address, callback)`` if given, see the module's docstring)."""
        if self._running:
            raise RuntimeError("create every service before start()")
        service = self._node.create_service(srv_type, srv_name, callback,
                                            qos_profile=qos_profile,
                                            callback_group=self._group)
        self._services.append((service, callback, native))
        return service

    # -- the loop ------------------------------------------------------------------------

    def _run(self) -> None:
        context = self._node.context
        timeout_ns = int(WAIT_SLICE_S * 1e9)
        wait_set = _rclpy.WaitSet(0, 1, 0, 0, len(self._services), 0, context.handle)
        while self._running and context.ok():
            try:
                with ExitStack() as held:
                    for service, _, _ in self._services:
                        held.enter_context(service.handle)
                    held.enter_context(self._wake.handle)
                    held.enter_context(context.handle)
                    wait_set.clear_entities()
                    for service, _, _ in self._services:
                        wait_set.add_service(service.handle)
                    wait_set.add_guard_condition(self._wake.handle)
                    wait_set.wait(timeout_ns)
                    ready = wait_set.get_ready_entities("service")
            except InvalidHandle:       # the node is being destroyed
                return
            except Exception as exc:    # noqa: BLE001 -- e.g. the context shut down mid-wait
                if self._running and context.ok():
                    self._node.get_logger().error(f"service thread: wait failed: {exc!r}")
                return
            for service, callback, native in self._services:
                if service.handle.pointer in ready:
                    for _ in range(BATCH):
                        took = (self._serve(service, callback) if native is None
                                else self._serve_natively(service, callback, native))
                        if not took:
                            break

    def _serve_natively(self, service: Service, callback: Callable[..., Any],
                        native: Native) -> bool:
        """Take and answer one request by ``native``; False when there was none to take
        or it failed (logged; a request it took is answered all the same, and any other
        waiting keeps the service ready for the next wait)."""
        try:
            with service.handle:
                return native(service.handle.pointer, callback)
        except InvalidHandle:
            return False
        except Exception as exc:        # noqa: BLE001 -- a request must never kill the thread
            self._node.get_logger().error(f"{service.srv_name}: {exc!r}")
            return False

    def _serve(self, service: Service, callback: Callable[[Any, Any], Any]) -> bool:
        """Take and answer one request; False when there was none to take."""
        try:
            with service.handle:
                request, header = service.handle.service_take_request(service.srv_type.Request)
        except InvalidHandle:
            return False
        if header is None:              # the queue is empty
            return False
        response = service.srv_type.Response()
        try:
            response = callback(request, response)
        except Exception as exc:        # noqa: BLE001 -- a request must never kill the thread
            self._node.get_logger().error(f"{service.srv_name}: callback raised {exc!r}")
            response = service.srv_type.Response()
        try:
            service.send_response(response, header)
        except (InvalidHandle, TypeError) as exc:
            self._node.get_logger().error(f"{service.srv_name}: cannot answer: {exc!r}")
        return True
