"""Helpers of the recorder/player tests (the test publisher's command line)."""

from __future__ import annotations

import sys
from pathlib import Path

HELPER = Path(__file__).with_name("_publisher_helper.py")


def publisher_command(report: Path, duration_s: float, setpoint_hz: float = 0.0,
                      description: str = "<robot name='kr6_2'/>") -> list[str]:
    """The test publisher (1 kHz /joint_states, latched /robot_description)."""
    return [sys.executable, str(HELPER), "--report", str(report), "--duration",
            str(duration_s), "--setpoint-hz", str(setpoint_hz), "--description", description]
