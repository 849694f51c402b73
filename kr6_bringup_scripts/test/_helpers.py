"""Helpers of the recorder/player tests (processes, logs, bounded waits)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from kr6_bringup_scripts.processes import NodeProcess

HELPER = Path(__file__).with_name("_publisher_helper.py")


def publisher_command(report: Path, duration_s: float, setpoint_hz: float = 0.0,
                      description: str = "<robot name='kr6_2'/>") -> list[str]:
    """The test publisher (1 kHz /joint_states, latched /robot_description)."""
    return [sys.executable, str(HELPER), "--report", str(report), "--duration",
            str(duration_s), "--setpoint-hz", str(setpoint_hz), "--description", description]


def wait_for_log(proc: NodeProcess, *texts: str, timeout_s: float) -> None:
    """Wait (bounded) until every text is in the process's log; fail with its tail."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            log = proc.log_path.read_text(errors="replace")
        except OSError:
            log = ""
        if all(t in log for t in texts):
            return
        if not proc.alive():
            break
        time.sleep(0.05)
    raise AssertionError(f"{proc.name}: {texts} not in its log within {timeout_s} s "
                         f"(alive={proc.alive()}):\n{proc.tail(40)}")


def wait_exit(proc: NodeProcess, timeout_s: float) -> int:
    """Wait (bounded) for a process to end on its own; its return code."""
    assert proc.popen is not None
    try:
        return proc.popen.wait(timeout=timeout_s)
    except Exception:
        raise AssertionError(f"{proc.name} still running after {timeout_s} s:\n"
                             f"{proc.tail(40)}") from None
