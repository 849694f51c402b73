"""Fixtures of the kr6_bringup_scripts tests: private DDS domains, cleaned-up processes."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterator

import pytest

from kr6_bringup_scripts.domain import DomainLease, lease_domain
from kr6_bringup_scripts.processes import NodeProcess


@pytest.fixture(autouse=True, scope="session")
def _dds_on_this_host() -> Iterator[None]:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    yield


@pytest.fixture
def domain() -> Iterator[DomainLease]:
    """A ROS domain id of this test's own (released afterwards)."""
    lease = lease_domain()
    try:
        yield lease
    finally:
        lease.release()


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """``start(name, cmd, env)``: a child process stopped (SIGINT..SIGKILL) at teardown."""
    started: list[NodeProcess] = []

    def start(name: str, cmd: list[str], env: dict[str, str]) -> NodeProcess:
        proc = NodeProcess.start(name, cmd, env, tmp_path / "logs")
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in reversed(started):
            proc.stop(grace_s=5.0)
