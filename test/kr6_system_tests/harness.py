"""Harness of the system tests: a private domain, node processes, an in-test ROS node."""

from __future__ import annotations

import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from kr6_bringup_scripts.domain import DomainLease, lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from kr6_description.ros.client import spin_until

#: Upper bound for a node process to come up (spawn → endpoints ready is 1-2 s here).
NODE_START_TIMEOUT_S = 20.0
#: Upper bound for one ``./kr6`` client command (its own waits are bounded far below).
CLI_TIMEOUT_S = 120.0


@dataclass
class RosTestSession:
    """A leased domain, the nodes started on it and a client node in this process."""

    lease: DomainLease
    log_dir: Path
    context: Context
    node: Node
    executor: SingleThreadedExecutor
    processes: list[NodeProcess] = field(default_factory=list)

    def start(self, name: str, ros_args: list[str] | None = None,
              args: list[str] | None = None, log_dir: Path | None = None) -> NodeProcess:
        """Start a workspace node as its own process on the session's domain (its log in
        ``log_dir``, default the session's)."""
        proc = NodeProcess.start(name, node_command(name, ros_args, args), self.lease.env,
                                 log_dir or self.log_dir)
        self.processes.append(proc)
        return proc

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        return spin_until(self.executor, predicate, timeout_s)

    def wait_for_service(self, client: Any, proc: NodeProcess | None = None,
                         timeout_s: float = NODE_START_TIMEOUT_S) -> None:
        """Bounded wait for a server; fails with the node's log if it died or timed out."""
        ok = self.spin_until(lambda: client.service_is_ready() or (
            proc is not None and not proc.alive()), timeout_s)
        if not ok or not client.service_is_ready():
            tail = proc.tail() if proc is not None else ""
            raise AssertionError(f"{client.srv_name} not available after {timeout_s} s\n{tail}")

    def run_cli(self, *args: str) -> tuple[subprocess.CompletedProcess, float]:
        """Run ``./kr6 ARGS`` (the CLI clients) on the session's domain; (result, seconds)."""
        return run_cli(self.lease.env, *args)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.01, deadline - time.monotonic()))


def run_cli(env: dict[str, str], *args: str) -> tuple[subprocess.CompletedProcess, float]:
    """Run ``./kr6 ARGS`` (the CLI clients, kr6_bringup_scripts.cli) in ``env``;
    (result, seconds it took)."""
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "kr6_bringup_scripts.cli", *args],
                            env=env, capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    return result, time.monotonic() - started


@contextmanager
def ros_test_session(log_dir: Path, name: str = "kr6_test_client") -> Iterator[RosTestSession]:
    """Lease a domain, init rclpy on it, yield the session; always clean everything up."""
    lease = lease_domain()
    lease.apply()
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    session = RosTestSession(lease, log_dir, context, node, executor)
    try:
        yield session
    finally:
        for proc in reversed(session.processes):
            proc.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        lease.release()
