"""Unit tests of the sessions of the tools: the domain lease handed to children, the client
session (kr6_description.ros.client) and the stack session of tests and benchmarks."""

from __future__ import annotations

import subprocess
import sys
import time
from xml.etree import ElementTree

import pytest
from std_srvs.srv import Trigger

from kr6_bringup_scripts.domain import (LOCALHOST_PARTICIPANTS, PROFILE_VARIABLE,
                                        RMW_LOCALHOST_PARTICIPANTS, NoFreeDomainError,
                                        lease_domain, localhost_peers_profile,
                                        metatraffic_port, ros_environment)
from kr6_bringup_scripts.session import StackSession
from kr6_description.ros.client import ClientSession, ServiceTimeoutError

#: Bound for a short child process to start, print and exit on a loaded host (s).
CHILD_TIMEOUT_S = 30.0
#: A service call to nobody must give up within its bound plus this (s).
CALL_SLACK_S = 2.0

#: Leases a domain, starts a grandchild holding it (reads stdin until EOF), exits
#: without releasing: what ``./kr6 up`` does.
_PARENT = """
import subprocess, sys
from kr6_bringup_scripts.domain import lease_domain
lease = lease_domain()
child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                         pass_fds=lease.fds)
print(lease.domain_id, flush=True)
"""


def _leasable(domain_id: int) -> bool:
    try:
        lease_domain(preferred=domain_id).release()
    except NoFreeDomainError:
        return False
    return True


def test_a_child_given_the_lease_fds_holds_the_domain_after_its_parent_exits():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        domain_id = int(parent.stdout.readline())
        assert parent.wait(timeout=CHILD_TIMEOUT_S) == 0
        assert not _leasable(domain_id), "the grandchild should still hold the lease"
    finally:
        parent.stdin.close()            # the grandchild reads EOF and exits
        parent.wait(timeout=CHILD_TIMEOUT_S)
    deadline = time.monotonic() + CHILD_TIMEOUT_S
    while not _leasable(domain_id):
        assert time.monotonic() < deadline, "the lease outlived its last holder"
        time.sleep(0.05)


def test_a_released_lease_has_no_fds():
    lease = lease_domain()
    assert len(lease.fds) == 1
    lease.release()
    assert lease.fds == ()


def test_client_session_bounds_a_call_to_nobody_and_closes_once(domain):
    with ClientSession("kr6_test_session", domain_id=domain.domain_id) as session:
        client = session.client(Trigger, "/kr6_test/nobody")
        started = time.monotonic()
        with pytest.raises(ServiceTimeoutError, match="no server"):
            session.call(client, Trigger.Request(), timeout_s=0.5)
        assert time.monotonic() - started < 0.5 + CALL_SLACK_S
        assert session.spin_until(lambda: True, 0.0)
        assert not session.spin_until(lambda: False, 0.05)
    assert not session.context.ok()
    session.close()                     # idempotent


def test_stack_session_stops_its_processes_and_releases_its_domain(tmp_path):
    session = StackSession("kr6_test_stack", tmp_path / "logs")
    domain_id = session.lease.domain_id
    proc = session.start_command("sleeper", [sys.executable, "-c",
                                             "import time; time.sleep(600)"])
    assert session.env["ROS_DOMAIN_ID"] == str(domain_id)
    assert not _leasable(domain_id)
    session.close()
    assert not proc.alive() and session.processes == []
    assert _leasable(domain_id)
    assert not session.context.ok()


def test_the_localhost_profile_lists_the_ids_the_rmw_leaves_out():
    domain_id = 17
    path = localhost_peers_profile(domain_id)
    assert localhost_peers_profile(domain_id) == path           # the same file each time
    ports = [int(e.text) for e in ElementTree.parse(path).iter()
             if e.tag.endswith("port")]
    assert ports == [metatraffic_port(domain_id, k)
                     for k in range(RMW_LOCALHOST_PARTICIPANTS, LOCALHOST_PARTICIPANTS)]
    assert metatraffic_port(0, 0) == 7410 and metatraffic_port(1, 2) == 7664  # RTPS 9.6.1.1
    assert metatraffic_port(100, LOCALHOST_PARTICIPANTS - 1) + 1 < 32768    # not ephemeral


def test_ros_environment_names_the_profile_unless_the_user_configured_fast_dds():
    base = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env = ros_environment(5, base)
    assert env[PROFILE_VARIABLE] == str(localhost_peers_profile(5))
    assert ros_environment(6, env)[PROFILE_VARIABLE] == str(localhost_peers_profile(6))
    for own in ({PROFILE_VARIABLE: "/etc/mine.xml"}, {"FASTDDS_DEFAULT_PROFILES_FILE": "x"}):
        assert ros_environment(5, {**base, **own}).get(PROFILE_VARIABLE) == own.get(
            PROFILE_VARIABLE)
    assert PROFILE_VARIABLE not in ros_environment(
        5, {**env, "ROS_DISCOVERY_SERVER": "127.0.0.1:11811"})
    assert PROFILE_VARIABLE not in ros_environment(
        5, {**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
