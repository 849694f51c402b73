"""System test: under LOCALHOST, processes beyond the 32nd on this host still find each
other (issue 14: ``./kr6 up --robots 6`` is 32 processes; a seventh robot's nodes and a
late client got ids rmw_fastrtps_cpp never announces to).

rmw_fastrtps_cpp 8.4 announces each participant to ids 0..31 on 127.0.0.1 only, so two
processes with ids of 32 and more never meet: the control pair below, started without
kr6's profile of initial peers, stays apart. The pair started with the environment every
kr6 process gets (:func:`kr6_bringup_scripts.domain.ros_environment`) finds each other.
"""

from __future__ import annotations

import sys
from pathlib import Path

from kr6_bringup_scripts.domain import (PROFILE_VARIABLE, RMW_LOCALHOST_PARTICIPANTS,
                                        metatraffic_port)
from kr6_bringup_scripts.processes import NodeProcess, NodeStartError

PEER = Path(__file__).with_name("crowd_peer.py")
#: Participants of the crowd: with the session's client, every id the rmw announces to
#: is taken, and more.
CROWD = RMW_LOCALHOST_PARTICIPANTS + 1
#: Bound for the crowd's participants to exist (about 3 s here, idle).
CROWD_TIMEOUT_S = 120.0
#: Bound for a pair with the profile to match and deliver (about 1 s here, idle).
MATCH_TIMEOUT_S = 60.0
#: How long the control pair is watched: several of Fast DDS's 3 s announcement periods.
CONTROL_WATCH_S = 10.0


def bound_udp_ports() -> set[int]:
    """Local ports of every IPv4 UDP socket on this host (``/proc/net/udp``)."""
    lines = Path("/proc/net/udp").read_text(encoding="ascii").splitlines()[1:]
    return {int(line.split()[1].split(":")[1], 16) for line in lines}


def test_processes_beyond_the_rmw_s_32_localhost_ids_find_each_other(ros):
    env = ros.env
    assert PROFILE_VARIABLE in env, "ros_environment did not name the profile of peers"
    crowd = ros.start_command("crowd", [sys.executable, str(PEER), "crowd", str(CROWD)])
    crowd.wait_for_log("ready", timeout_s=CROWD_TIMEOUT_S)
    domain = ros.lease.domain_id
    taken = bound_udp_ports()
    free = [k for k in range(RMW_LOCALHOST_PARTICIPANTS)
            if metatraffic_port(domain, k) not in taken]
    assert not free, f"participant ids {free} are free: the pairs would not be beyond 31"

    control_env = {k: v for k, v in env.items() if k != PROFILE_VARIABLE}
    control = []
    for role in ("pub", "sub"):
        control.append(_start(ros, f"control_{role}", role, "/kr6_test/crowd/control",
                              control_env))
    pair = [_start(ros, f"pair_{role}", role, "/kr6_test/crowd/pair", env)
            for role in ("pub", "sub")]
    pair[1].wait_for_log("received", timeout_s=MATCH_TIMEOUT_S)
    control[1].wait_for_log("ready", timeout_s=MATCH_TIMEOUT_S)
    watched = _watch(control[1], CONTROL_WATCH_S)
    assert not watched, ("the control pair (no profile) matched: the crowd did not push it "
                         "beyond the rmw's 32 ids, so this test proves nothing")


def _start(ros, name: str, role: str, topic: str, env: dict[str, str]) -> NodeProcess:
    return ros.start_command(name, [sys.executable, str(PEER), role, topic], env=env)


def _watch(proc: NodeProcess, seconds: float) -> bool:
    """True if ``proc`` says ``received`` within ``seconds``."""
    try:
        proc.wait_for_log("received", timeout_s=seconds)
    except NodeStartError:
        return False
    return True
