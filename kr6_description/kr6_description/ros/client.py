"""Clients of the stack: one client session, bounded service calls with resend, graph waits.

``spin_until_future_complete`` of rclpy 7.1.6 grows slower with every call (see
ROS_ON_PIP.md), so everything here spins the executor with ``spin_once`` instead.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import rclpy
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher

from kr6_description.ros import qos


class ServiceTimeoutError(TimeoutError):
    """A service call got no answer (or found no server) within its time bound."""


def spin_until(executor: Executor, predicate: Callable[[], bool], timeout_s: float,
               step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or ``timeout_s`` passes.

    Every ``spin_once`` gets the same timeout ``step_s`` (the bound may be passed by up
    to one step): rclpy 7.1.6 keeps the handlers of one wait for the next ``spin_once``
    only if its arguments are unchanged, and otherwise waits anew and runs the first
    ready entity, subscriptions before clients -- with a shrinking timeout, a node whose
    subscriptions always had data waiting never took a service's answer (a namespaced
    cell under a CPU hog: no answer in 60 s while another process got one at once).
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        executor.spin_once(timeout_sec=step_s)
    return True


class ClientSession:
    """A client node of the stack with its own context and executor, in this process.

    The one session of every tool that talks to the stack (the CLI, bring-up, the
    benchmarks, the system tests). ``domain_id`` None: the environment's
    ``ROS_DOMAIN_ID``. The node lives in ``namespace``, so the contract's relative names
    (``names.py``) reach the stack of that namespace. Close it (or use it as a context
    manager) to shut its context down.
    """

    def __init__(self, name: str, domain_id: int | None = None, namespace: str = "/") -> None:
        self._closed = False
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        try:
            self.node: Node = rclpy.create_node(name, namespace=namespace,
                                                context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise

    def client(self, srv_type: Any, srv_name: str) -> Client:
        """A client of ``srv_name`` on the project's service QoS."""
        return self.node.create_client(srv_type, srv_name, qos_profile=qos.SERVICES)

    def call(self, client: Client, request: Any, timeout_s: float = 5.0,
             attempts: int = 3) -> Any:
        """:func:`call_service` on this session's executor."""
        return call_service(self.executor, client, request, timeout_s, attempts)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``predicate()`` holds or ``timeout_s`` passes (:func:`spin_until`)."""
        return spin_until(self.executor, predicate, timeout_s)

    def spin_for(self, seconds: float) -> None:
        """Spin (handle callbacks) for ``seconds``."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(0.01, remaining))

    def close(self) -> None:
        """Shut down the executor, the node and the context; idempotent."""
        if self._closed:
            return
        self._closed = True
        self.executor.shutdown()
        # rclpy 7.1.6's destroy_node leaves action clients and servers (waitables), and
        # each holds the node's handle: the participant then outlived the context until
        # the garbage collector came (a test that ran next on the same domain id saw the
        # previous test's client node).
        for waitable in list(self.node.waitables):
            destroy = getattr(waitable, "destroy", None)
            if destroy is not None:
                destroy()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "ClientSession":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def call_service(executor: Executor, client: Client, request: Any, timeout_s: float = 5.0,
                 attempts: int = 3) -> Any:
    """Call a service; the whole call is bounded by ``timeout_s`` (s), whatever happens.

    Waits for the server within that bound, then sends the request up to ``attempts``
    times, each given an equal share of ``timeout_s`` (the last one what is left):
    ``wait_for_service`` can return before the server has matched the client, so the
    first call right after start may be lost. Raises :class:`ServiceTimeoutError`
    (server never seen, or no answer: e.g. killed) once ``timeout_s`` has passed.
    """
    started = time.monotonic()
    deadline = started + timeout_s
    share = timeout_s / max(1, attempts)
    sent = 0
    while sent < attempts:
        if not spin_until(executor, client.service_is_ready, deadline - time.monotonic()):
            break
        future = client.call_async(request)
        sent += 1
        remaining = deadline - time.monotonic()
        slot = remaining if sent == attempts else min(share, remaining)
        if spin_until(executor, future.done, slot):
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            break
    waited = time.monotonic() - started
    if sent == 0:
        raise ServiceTimeoutError(f"{client.srv_name}: no server within {waited:.1f} s")
    raise ServiceTimeoutError(
        f"{client.srv_name}: no answer within {waited:.1f} s ({sent} request(s) sent)")


def subscribers_matched(node: Node, publisher: Publisher, at_least: int = 1) -> bool:
    """True once ``publisher`` has matched every subscription that discovery shows on its
    topic, and at least ``at_least``: a message published now reaches all of them.

    (A volatile DDS writer delivers only to readers it has matched: a message sent before
    that is lost for the reader, whatever the reliability.)
    """
    return publisher.get_subscription_count() >= max(
        at_least, node.count_subscribers(publisher.topic_name))


def wait_for_subscribers(node: Node, publisher: Publisher, timeout_s: float,
                         executor: Executor | None = None, at_least: int = 1) -> bool:
    """Bounded wait for :func:`subscribers_matched`; spins ``executor`` meanwhile if
    given (matching itself needs no spinning)."""
    if executor is not None:
        return spin_until(executor, lambda: subscribers_matched(node, publisher, at_least),
                          timeout_s)
    deadline = time.monotonic() + timeout_s
    while not subscribers_matched(node, publisher, at_least):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True
