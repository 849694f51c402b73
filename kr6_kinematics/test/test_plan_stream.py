"""Windows of a plan: on time they are the plan; after a stall they stay on its path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import MotionPlanner, MotionSegment
from kr6_kinematics.plan_stream import PlanStream

T0 = 1000.0
#: A ROS clock reading of today (s): t0 + k dt is off its grid point by up to 2.4e-7 s.
T0_EPOCH = 1797361053.5734522
PERIOD, LEAD = 0.1, 0.15
EXACT = 1e-9
CONTINUOUS_Q = 1e-6      # rad between consecutive references at a window switch
PATH_TOL_M = 1e-6


@pytest.fixture(scope="module")
def lin_plan():
    kin = Kinematics()
    q0 = np.array([0.0, -0.4, 0.3, 0.2, 1.2, 0.1])
    X = kin.forward_kinematics(q0).copy()
    X[:3, 3] += [0.0, -0.35, -0.1]
    return MotionPlanner(kin).plan([MotionSegment.lin(X, cartesian_velocity=0.4)], q0,
                                   np.zeros(6), np.zeros(6))


def _follow(stream: PlanStream, send_times: list[float], until: float, dt: float = 1e-3):
    """What the controller samples: at each time the newest window sent by then
    (windows take over at their first sample, as the controller does)."""
    windows, refs, t = [], [], T0
    pending = list(send_times)
    while t < until:
        while pending and pending[0] <= t + 1e-12:
            windows.append(stream.window(pending.pop(0)))
        w = next((w for w in reversed(windows) if w.tau[0] <= t + 1e-12), None)
        if w is not None:
            i = int(round((t - w.tau[0]) / stream.dt))
            if i < len(w.tau):
                refs.append((t, w.q[min(i, len(w.tau) - 1)], w.s[min(i, len(w.tau) - 1)]))
        t += stream.dt
    return refs


def test_windows_on_time_are_the_plan_at_its_stamps(lin_plan):
    stream = PlanStream(lin_plan, T0, PERIOD, LEAD)
    sends = [T0 - 0.02] + [T0 + k * PERIOD for k in range(1, 40)]
    refs = _follow(stream, sends, T0 + lin_plan.duration)
    for t, q, s in refs:
        assert abs(s - (t - T0)) < EXACT
        np.testing.assert_allclose(q, lin_plan.evaluate(t - T0)[0], atol=EXACT)
    assert stream.stalls == 0


def test_windows_at_a_ros_epoch_continue_the_plan_time_exactly(lin_plan):
    """Each window starts at the plan time its grid point has (no sample skipped at a
    window switch, however ``t0 + k dt`` rounds at 1.8e9 s)."""
    stream = PlanStream(lin_plan, T0_EPOCH, PERIOD, LEAD)
    rng = np.random.default_rng(7)
    now = T0_EPOCH - 0.02
    while not stream.done(now):
        w = stream.window(now)
        n = min(w.tail, len(w.tau))
        np.testing.assert_allclose(w.s[:n], (w.k0 + np.arange(n)) * stream.dt, atol=EXACT)
        np.testing.assert_allclose(w.q[:n], lin_plan.evaluate(w.s[:n])[0], atol=EXACT)
        np.testing.assert_array_equal(w.time_from_start, np.arange(len(w.tau)) * stream.dt)
        now += PERIOD + rng.uniform(0.0, 0.01)
    assert stream.stalls == 0


def test_a_window_arriving_after_the_tail_began_takes_over_without_a_jump(lin_plan):
    """A window computed 140 ms late (before the previous one's tail) that arrives
    40 ms later (in the tail, a loaded host): the controller's reference stays
    continuous, the robot having slowed down on the path meanwhile."""
    stream = PlanStream(lin_plan, T0, PERIOD, LEAD)
    first = stream.window(T0 - 0.02)
    late = stream.window(T0 + 0.24)
    arrival = T0 + 0.28
    assert first.tau[first.tail] < arrival < late.tau[stream.margin_steps]
    refs, t = [], T0
    while t < late.tau[-1]:
        w = first if t < arrival else late
        refs.append(w.q[int(round((t - w.tau[0]) / stream.dt))])
        t += stream.dt
    step = np.abs(np.diff(np.array(refs), axis=0)).max()
    v_max = np.abs(lin_plan.v).max()
    assert step <= v_max * stream.dt * (1 + 1e-6), "no jump of the reference"
    assert stream.stalls == 1, "the slow-down is reported"


@pytest.mark.parametrize("stall", [0.3, 1.0])
def test_a_stall_longer_than_the_lead_slows_down_on_the_path_and_resumes(lin_plan, stall):
    stream = PlanStream(lin_plan, T0, PERIOD, LEAD)
    sends = [T0 - 0.02, T0 + 0.1, T0 + 0.2]
    resume = T0 + 0.2 + stall
    sends += [resume + k * PERIOD for k in range(0, 60)]
    refs = _follow(stream, sends, resume + lin_plan.duration + 1.0)
    assert stream.stalls == 1
    q = np.array([r[1] for r in refs])
    s = np.array([r[2] for r in refs])
    assert np.all(np.diff(s) >= -EXACT), "the plan time never runs back"
    assert np.abs(np.diff(q, axis=0)).max() < 0.01, "no jump of the reference"
    kin = lin_plan.kinematics
    d = lin_plan.path_deviation(q, s)
    p = kin.forward_kinematics_batch(q)[:, :3, 3]
    p_plan = kin.forward_kinematics_batch(lin_plan.evaluate(s)[0])[:, :3, 3]
    assert np.abs(p - p_plan).max() < PATH_TOL_M, "every reference is a point of the plan"
    assert math.isclose(s[-1], lin_plan.duration), "it reaches the end"
    assert np.nanmax(d) < PATH_TOL_M, "on the programmed line"


def test_the_tail_brakes_within_the_limits_and_ends_at_rest(lin_plan):
    stream = PlanStream(lin_plan, T0, PERIOD, LEAD)
    stream.window(T0 - 0.02)
    w = stream.window(T0 + 0.3)
    assert w.tail < len(w.tau)
    assert w.rate[-1] == 0.0 and np.abs(w.v[-1]).max() < EXACT
    a_max = lin_plan.kinematics.model.a_max
    assert (np.abs(w.a[w.tail:]) <= 1.5 * a_max).all()
