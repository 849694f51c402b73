"""System test: ./kr6 up / status / down as processes; a killed node is reported."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.cli import EXIT_NO_ANSWER
from kr6_bringup_scripts.domain import lease_domain
from kr6_bringup_scripts.processes import pid_alive
from kr6_system_tests.harness import run_cli

UP_TIMEOUT_S = 90.0
DOWN_TIMEOUT_S = 60.0
EXIT_WAIT_S = 10.0
#: ``./kr6 topics`` runs: with a CPU hog beside it a node may announce its topics after
#: one run has seen the others settle (discovery is per participant).
TOPICS_TRIES = 3


def _bringup(runs_dir, *args: str, env: dict, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kr6_bringup_scripts.bringup", "--runs-dir",
                           str(runs_dir), *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def _wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(pid_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if pid_alive(p)]


def _maps_scipy_spatial(pid: int) -> bool:
    """Whether the process has scipy.spatial's extension modules mapped (it imported it)."""
    with open(f"/proc/{pid}/maps", encoding="utf-8") as maps:
        return any("scipy/spatial" in line for line in maps)


def _down_and_gone(runs_dir, env: dict, pids: list[int]) -> None:
    """``down`` succeeds and every node of the stack has exited (bounded)."""
    down = _bringup(runs_dir, "down", env=env, timeout=DOWN_TIMEOUT_S)
    assert down.returncode == 0, down.stdout + down.stderr
    assert not _wait_gone(pids, EXIT_WAIT_S)


def _kill_survivors(pids: list[int]) -> None:
    """SIGKILL what a failed test left of its stack."""
    for pid in pids:
        if pid_alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_up_status_kill_down_leaves_nothing_behind(tmp_path):
    runs = tmp_path / "runs"
    with lease_domain() as lease:
        env = lease.env
        pids: list[int] = []
        try:
            up = _bringup(runs, "up", "--domain", str(lease.domain_id),
                          "--param", "foxglove_bridge:port:=0", env=env, timeout=UP_TIMEOUT_S)
            state = json.loads((runs / "current" / "state.json").read_text())
            pids = [n["pid"] for n in state["nodes"]]
            assert up.returncode == 0, up.stdout + up.stderr
            assert state["domain_id"] == lease.domain_id
            names = [n["name"] for n in state["nodes"]]
            assert names == ["robot_state_publisher", "kinematics_server",
                             "dynamics_server", "sim_robot", "motion_server",
                             "foxglove_bridge"]
            assert all(n["ready_s"] is not None for n in state["nodes"])
            for name in names:
                assert name in up.stdout
            with_scipy = [n["name"] for n in state["nodes"] if _maps_scipy_spatial(n["pid"])]
            assert with_scipy == ["motion_server"], \
                f"{with_scipy}: only motion_server (LIN/CIRC) loads scipy.spatial at start " \
                f"(0.25 s and 35 MB each)"
            status = _bringup(runs, "status", env=env, timeout=30)
            assert status.returncode == 0, status.stdout + status.stderr

            victim = next(n for n in state["nodes"] if n["name"] == "kinematics_server")
            os.kill(victim["pid"], signal.SIGKILL)
            assert not _wait_gone([victim["pid"]], EXIT_WAIT_S)
            status = _bringup(runs, "status", env=env, timeout=30)
            assert status.returncode == 1
            assert "not running: kinematics_server" in status.stderr
            others = [n["pid"] for n in state["nodes"] if n["name"] != "kinematics_server"]
            assert all(pid_alive(p) for p in others), status.stdout

            _down_and_gone(runs, env, pids)
        finally:
            _kill_survivors(pids)


def test_up_reports_a_node_that_cannot_start(tmp_path):
    runs = tmp_path / "runs"
    with lease_domain() as lease:
        env = lease.env
        result = _bringup(runs, "up", "--only", "robot_state_publisher,foxglove_bridge",
                          "--no-bridge", "--domain", str(lease.domain_id), "--timeout", "20",
                          env=env, timeout=60)
        assert result.returncode == 0, result.stderr
        state = json.loads((runs / "current" / "state.json").read_text())
        assert [n["name"] for n in state["nodes"]] == ["robot_state_publisher"]
        _bringup(runs, "down", env=env, timeout=DOWN_TIMEOUT_S)
        bad_file = tmp_path / "broken.yaml"
        bad_file.write_text("format: kr6_robot_parameters/1\n")
        result = subprocess.run(
            [sys.executable, "-m", "kr6_bringup_scripts.bringup", "--runs-dir", str(runs),
             "up", "--only", "robot_state_publisher", "--domain", str(lease.domain_id),
             "--timeout", "20", "--param", f"robot_state_publisher:parameter_file:="
             f"{bad_file}"], env=env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 1
        assert "robot_state_publisher did not come up" in result.stderr
        assert "dh: missing" in result.stderr


def test_up_two_robots_namespaced_recorded_and_addressed_by_the_clients(tmp_path):
    """``up --robots 2``: each robot's nodes in its namespace (a --param for one robot),
    bases ``--spacing`` apart in world, one recorder with both robots' topics; the
    clients reach each robot with --namespace, and no stack answers in the root."""
    runs, bag = tmp_path / "runs", tmp_path / "cell.mcap"
    with lease_domain() as lease:
        env = lease.env
        pids: list[int] = []
        try:
            up = _bringup(runs, "up", "--robots", "2", "--spacing", "3",
                          "--only", "robot_state_publisher,kinematics_server,sim_robot",
                          "--record", str(bag), "--domain", str(lease.domain_id),
                          "--param", "robot2/sim_robot:publish_rate:=100.0",
                          env=env, timeout=UP_TIMEOUT_S)
            state = json.loads((runs / "current" / "state.json").read_text())
            pids = [n["pid"] for n in state["nodes"]]
            assert up.returncode == 0, up.stdout + up.stderr
            assert state["namespaces"] == ["/robot1", "/robot2"]
            assert [n["name"] for n in state["nodes"]] == [
                f"robot{k}/{name}" for k in (1, 2)
                for name in ("robot_state_publisher", "kinematics_server", "sim_robot")
            ] + ["kr6_record"]
            assert "robot2/sim_robot" in _bringup(runs, "status", env=env, timeout=30).stdout

            for ns in ("robot1", "/robot2"):
                fk, _ = run_cli(env, "fk", "0", "0", "0", "0", "0", "0", "--namespace", ns,
                                "--timeout", "10")
                assert fk.returncode == 0 and fk.stdout.startswith("tool0"), fk.stderr
                pose = re.findall(r"-?\d+\.\d+", fk.stdout)     # x y z, then qx qy qz qw
                ik, _ = run_cli(env, "ik", *pose, "--namespace", ns, "--timeout", "10")
                assert ik.returncode == 0 and ik.stdout.startswith("best"), ik.stderr
            wanted = {"/robot2/joint_states", "/robot2/robot_description", "/tf_static"}
            for _ in range(TOPICS_TRIES):      # a starved node may announce itself late
                topics, _ = run_cli(env, "topics", "--namespace", "robot2", "--timeout", "10")
                listed = {line.split()[0] for line in topics.stdout.splitlines()}
                if wanted <= listed:
                    break
            assert wanted <= listed, topics.stdout
            assert not {t for t in listed if t.startswith("/robot1/")}, topics.stdout
            root, _ = run_cli(env, "fk", "0", "0", "0", "0", "0", "0", "--timeout", "2")
            assert root.returncode == EXIT_NO_ANSWER, root.stdout + root.stderr

            _down_and_gone(runs, env, pids)
        finally:
            _kill_survivors(pids)
    times: dict[str, list[int]] = {}
    bases = {}
    for channel, _schema, message in bag_tools.iter_messages(bag):
        times.setdefault(channel.topic, []).append(message.log_time)
        if channel.topic == "/tf_static":
            for t in deserialize_message(message.data, TFMessage).transforms:
                if t.header.frame_id == "world":
                    bases[t.child_frame_id] = t.transform.translation.y
    assert bases == {"robot1/base_link": 0.0, "robot2/base_link": 3.0}
    assert "/joint_states" not in times

    def rate(topic: str) -> float:
        stamps = times[topic]
        return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    assert rate("/robot1/joint_states") == pytest.approx(250.0, rel=0.1)
    assert rate("/robot2/joint_states") == pytest.approx(100.0, rel=0.1)
    assert {"/robot1/robot_description", "/robot2/robot_description"} <= set(times)
