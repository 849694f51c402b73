"""Unit tests of sim_robot's realtime pacing (real_time_factor), no DDS."""

from __future__ import annotations

import pytest

from kr6_dynamics.sim_robot import Pacing

DT = 1e-3


def test_pacing_runs_factor_times_the_wall_clock():
    pacing = Pacing(wall0=100.0, step0=0, step_wall=DT / 2.0)
    assert pacing.due(0) == 100.0
    assert pacing.due(1000) == pytest.approx(100.5), "1 s simulated in 0.5 s at factor 2"


def test_a_new_factor_keeps_the_schedule_up_to_the_current_step():
    pacing = Pacing(wall0=10.0, step0=0, step_wall=DT)
    slower = pacing.with_factor(step=2000, dt=DT, factor=0.5)
    assert slower.due(2000) == pytest.approx(pacing.due(2000)) == pytest.approx(12.0)
    assert slower.due(3000) == pytest.approx(14.0), "1 s simulated in 2 s at factor 0.5"
