"""The ./kr6 entry point: setup is idempotent, exec runs in the sourced environment."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KR6 = ROOT / "kr6"
TIMEOUT_S = 120.0


def _kr6(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(KR6), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=TIMEOUT_S)


def test_second_setup_is_a_no_op():
    _kr6("setup")
    again = _kr6("setup")
    assert again.returncode == 0, again.stderr
    assert "colcon build" not in again.stderr and "installing" not in again.stderr
    assert "[kr6] ready" in again.stderr


def test_exec_runs_in_the_sourced_environment_with_local_discovery():
    result = _kr6("exec", "--", "python", "-c",
                  "import os; from kr6_interfaces.srv import GetPositionIK; "
                  "print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "LOCALHOST"


def test_run_refuses_an_unknown_node_and_help_lists_the_commands():
    result = _kr6("run", "no_such_node")
    assert result.returncode != 0 and "no node 'no_such_node'" in result.stderr
    assert "./kr6 up" in _kr6("help").stdout
