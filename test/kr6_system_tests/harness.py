"""Harness of the system tests: a private domain, node processes, an in-test ROS node."""

from __future__ import annotations

import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from kr6_bringup_scripts.processes import NodeProcess
from kr6_bringup_scripts.session import StackSession

#: Upper bound for a node process to come up (spawn → endpoints ready is 1-2 s here).
NODE_START_TIMEOUT_S = 20.0
#: Upper bound for one ``./kr6`` client command (its own waits are bounded far below).
CLI_TIMEOUT_S = 120.0


class RosTestSession(StackSession):
    """A leased domain, the nodes started on it and a client node in this process."""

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
        return run_cli(self.env, *args)


def run_cli(env: dict[str, str], *args: str) -> tuple[subprocess.CompletedProcess, float]:
    """Run ``./kr6 ARGS`` (the CLI clients, kr6_bringup_scripts.cli) in ``env``;
    (result, seconds it took)."""
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "kr6_bringup_scripts.cli", *args],
                            env=env, capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    return result, time.monotonic() - started


def subscribes(node: Any, node_name: str, topic: str) -> bool:
    """``node_name`` (any namespace) has a subscription on ``topic``, by the graph's
    endpoint info (``get_subscriber_names_and_types_by_node`` missed a subscription
    made while the asking node had one on the same topic)."""
    return any(info.node_name == node_name
               for info in node.get_subscriptions_info_by_topic(topic))


@contextmanager
def ros_test_session(log_dir: Path, name: str = "kr6_test_client") -> Iterator[RosTestSession]:
    """Lease a domain, init rclpy on it, yield the session; always clean everything up."""
    with RosTestSession(name, log_dir) as session:
        yield session
