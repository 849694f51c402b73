"""A private stack for tests and benchmarks: a leased domain, node processes, a client."""

from __future__ import annotations

from pathlib import Path

from kr6_bringup_scripts.domain import DomainLease, lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from kr6_description.ros.client import ClientSession


class StackSession(ClientSession):
    """A :class:`ClientSession` on a leased private domain, with the node processes
    started on it (each logging to ``log_dir``).

    :meth:`close` stops the processes (last started first), shuts the client down and
    releases the domain; use it as a context manager.
    """

    def __init__(self, name: str, log_dir: Path, lease: DomainLease | None = None) -> None:
        self.lease = lease_domain() if lease is None else lease
        self.lease.apply()
        try:
            super().__init__(name, domain_id=self.lease.domain_id)
        except BaseException:
            self.lease.release()
            raise
        self.log_dir = Path(log_dir)
        self.processes: list[NodeProcess] = []

    @property
    def env(self) -> dict[str, str]:
        """The environment that puts a process on this session's domain."""
        return self.lease.env

    def start(self, name: str, ros_args: list[str] | None = None,
              args: list[str] | None = None, log_dir: Path | None = None) -> NodeProcess:
        """Start a workspace node as its own process on the session's domain (its log in
        ``log_dir``, default the session's)."""
        return self.start_command(name, node_command(name, ros_args, args), log_dir)

    def start_command(self, name: str, cmd: list[str], log_dir: Path | None = None,
                      env: dict[str, str] | None = None) -> NodeProcess:
        """Start ``cmd`` as a process named ``name`` on the session's domain (``env``:
        another environment than :attr:`env`, e.g. a test's control)."""
        proc = NodeProcess.start(name, cmd, self.env if env is None else env,
                                 log_dir or self.log_dir)
        self.processes.append(proc)
        return proc

    def close(self) -> None:
        """Stop every process, shut the client down, release the domain; idempotent."""
        try:
            while self.processes:
                self.processes.pop().stop()
        finally:
            try:
                super().close()
            finally:
                self.lease.release()
