"""Private DDS domains: every test run and demo gets a ROS_DOMAIN_ID of its own.

A domain id is leased by holding an exclusive ``flock`` on a file under the system
temporary directory, so parallel runs on this host (tests, CI clones, demos) never
share a domain. Discovery is kept on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE``
defaults to LOCALHOST).

Under LOCALHOST, rmw_fastrtps_cpp 8.4 announces each participant by unicast to the
metatraffic ports of participant ids 0..31 on 127.0.0.1 only (it sets the UDP transport's
``maxInitialPeersRange`` to 32: ``rmw_fastrtps_shared_cpp/src/participant.cpp``, tag
8.4.1), so two participants (processes) that both got an id of 32 or more never find each
other: a cell of six robots (32 processes and its clients) loses robots. Every process kr6
starts therefore also announces itself to ids 32..:data:`LOCALHOST_PARTICIPANTS` - 1,
through a Fast DDS XML profile of initial peers (:func:`localhost_peers_profile`).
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


#: Participant ids on 127.0.0.1 that rmw_fastrtps_cpp 8.4 announces to under LOCALHOST.
RMW_LOCALHOST_PARTICIPANTS = 32
#: Participant ids on 127.0.0.1 that every process kr6 starts announces to (a cell of 8
#: robots is 42 processes; ports stay below Linux's ephemeral range for every leasable id).
LOCALHOST_PARTICIPANTS = 64
#: RTPS 2.2 9.6.1.1: metatraffic unicast port = PB + DG * domain + d1 + PG * participant.
_PB, _DG, _D1, _PG = 7400, 250, 10, 2
#: Fast DDS 2.x reads its default XML profile from this variable.
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
_PROFILE_PREFIX = "fastdds-localhost-"


class NoFreeDomainError(RuntimeError):
    """Every leasable ROS domain id on this host is in use."""


def ros_environment(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of the environment (whole: see ROS_ON_PIP Trap 2) on ``domain_id``.

    Under LOCALHOST with rmw_fastrtps_cpp it names :func:`localhost_peers_profile` in
    :data:`PROFILE_VARIABLE`, unless a Fast DDS profile of the user's own or a discovery
    server is set.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("PYTHONUNBUFFERED", "1")
    ours = Path(env.get(PROFILE_VARIABLE, "")).name.startswith(_PROFILE_PREFIX)
    user_set = (not ours and PROFILE_VARIABLE in env) or any(
        key in env for key in ("FASTDDS_DEFAULT_PROFILES_FILE", "ROS_DISCOVERY_SERVER"))
    if (env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and not user_set
            and env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"):
        env[PROFILE_VARIABLE] = str(localhost_peers_profile(domain_id))
    elif ours:
        del env[PROFILE_VARIABLE]
    return env


def metatraffic_port(domain_id: int, participant_id: int) -> int:
    """The metatraffic unicast port of a participant (RTPS 2.2 9.6.1.1, default gains)."""
    return _PB + _DG * domain_id + _D1 + _PG * participant_id


def localhost_peers_profile(domain_id: int) -> Path:
    """A Fast DDS XML profile (the default participant's) whose initial peers are
    127.0.0.1's metatraffic ports of participant ids :data:`RMW_LOCALHOST_PARTICIPANTS`
    .. :data:`LOCALHOST_PARTICIPANTS` - 1 on ``domain_id``; the rmw adds ids 0..31 itself.

    Written once per domain under :data:`LOCK_DIR` (atomically; the same text each time).
    """
    locators = "".join(
        f"<locator><udpv4><address>127.0.0.1</address>"
        f"<port>{metatraffic_port(domain_id, k)}</port></udpv4></locator>"
        for k in range(RMW_LOCALHOST_PARTICIPANTS, LOCALHOST_PARTICIPANTS))
    text = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
            '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>\n'
            '<participant profile_name="kr6_localhost_peers" is_default_profile="true">'
            f'<rtps><builtin><initialPeersList>{locators}</initialPeersList></builtin></rtps>'
            '</participant>\n</profiles></dds>\n')
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    path = LOCK_DIR / f"{_PROFILE_PREFIX}{domain_id}.xml"
    if not path.is_file() or path.read_text(encoding="ascii") != text:
        scratch = path.with_name(f".{path.name}.{os.getpid()}")
        scratch.write_text(text, encoding="ascii")
        os.replace(scratch, path)
    return path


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
