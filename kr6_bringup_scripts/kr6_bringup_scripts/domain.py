"""Private DDS domains: every test run and demo gets a ROS_DOMAIN_ID of its own.

A domain id is leased by holding an exclusive ``flock`` on a file under the system
temporary directory, so parallel runs on this host (tests, CI clones, demos) never
share a domain. Discovery is kept on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE``
defaults to LOCALHOST).
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

#: Leasable ids: 1..100 (0 is everyone's default; ids above 101 collide with
#: ephemeral ports on Linux).
FIRST_DOMAIN = 1
LAST_DOMAIN = 100
LOCK_DIR = Path(tempfile.gettempdir()) / "kr6-domains"


class NoFreeDomainError(RuntimeError):
    """Every leasable ROS domain id on this host is in use."""


def ros_environment(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of the environment (whole: see ROS_ON_PIP Trap 2) on ``domain_id``."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass
class DomainLease:
    """A ROS domain id held by this process until :meth:`release` (or exit)."""

    domain_id: int
    _lock: IO[bytes] | None = field(default=None, repr=False)

    @property
    def env(self) -> dict[str, str]:
        """The environment to start node processes with."""
        return ros_environment(self.domain_id)

    @property
    def fds(self) -> tuple[int, ...]:
        """File descriptors a child process inherits (``pass_fds``) to hold the lease
        while it runs, also after this process has exited (:meth:`release` ends the
        lease for all holders); () once released."""
        return () if self._lock is None else (self._lock.fileno(),)

    def apply(self) -> None:
        """Put this process on the leased domain (before ``rclpy.init``)."""
        os.environ.update({k: v for k, v in self.env.items()
                           if k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                    "RMW_IMPLEMENTATION")})

    def release(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def lease_domain(preferred: int | None = None) -> DomainLease:
    """Lease a free domain id (``preferred`` first if given); raises NoFreeDomainError."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    start = os.getpid() % span
    order = [(start + k) % span + FIRST_DOMAIN for k in range(span)]
    if preferred is not None:
        order = [preferred] + [d for d in order if d != preferred]
    for domain_id in order:
        handle = open(LOCK_DIR / f"{domain_id}.lock", "ab")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            if preferred is not None and domain_id == preferred:
                raise NoFreeDomainError(f"ROS domain {preferred} is leased by another run")
            continue
        return DomainLease(domain_id, handle)
    raise NoFreeDomainError(f"all ROS domains {FIRST_DOMAIN}..{LAST_DOMAIN} are in use")
