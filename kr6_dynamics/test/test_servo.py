"""Servo core: setpoint playback (cubic Hermite, time-scaled slow-down when dry), references,
watchdog."""

from __future__ import annotations

import numpy as np
import pytest

from kr6_dynamics.servo import (RATE_RAMP_S, SLOW_DOWN_MARGIN_S, Reference, ServoGains,
                                SetpointStream, Watchdog)

SEED = 20261216
DT = 1e-3                   # s, the physics step
DELAY = 0.02                # s, setpoint_delay of the node
PERIOD = 0.004              # s, setpoints at 250 Hz
CUBIC_Q_TOL = 1e-12         # rad, Hermite on samples of a cubic vs the cubic
CUBIC_V_TOL = 1e-9          # rad/s
CUBIC_A_TOL = 1e-6          # rad/s^2 (rounding divided by h^2)
RESUME_JUMP_TOL = 1e-9      # rad, reference step at resume beyond what v_max * dt allows


def _cubic(rng: np.random.Generator):
    """q(t) = c0 + c1 t + c2 t^2 + c3 t^3 per joint, with its derivatives."""
    c = rng.uniform(-1.0, 1.0, (4, 6))

    def q(t: float) -> np.ndarray:
        return c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3

    def v(t: float) -> np.ndarray:
        return c[1] + 2 * c[2] * t + 3 * c[3] * t**2

    def a(t: float) -> np.ndarray:
        return 2 * c[2] + 6 * c[3] * t

    return q, v, a


def _feed(stream: SetpointStream, stamps: np.ndarray, q, v) -> None:
    for stamp in stamps:
        stream.push(float(stamp), q(stamp), v(stamp), np.full(6, 10.0 * stamp))


def test_hermite_playback_is_exact_on_a_cubic():
    rng = np.random.default_rng(SEED)
    q, v, a = _cubic(rng)
    stamps = np.cumsum(rng.uniform(0.5, 1.5, 60) * PERIOD)   # irregular spacing
    stream = SetpointStream(DELAY)
    _feed(stream, stamps, q, v)
    # While more than the slow-down margin is buffered, playback runs at rate 1.
    for t in np.arange(stamps[0] + DELAY + DT / 3,
                       stamps[-1] + DELAY - SLOW_DOWN_MARGIN_S, DT):
        ref = stream.sample(float(t), DT)
        play = t - DELAY
        np.testing.assert_allclose(ref.q, q(play), rtol=0, atol=CUBIC_Q_TOL)
        np.testing.assert_allclose(ref.v, v(play), rtol=0, atol=CUBIC_V_TOL)
        np.testing.assert_allclose(ref.a, a(play), rtol=0, atol=CUBIC_A_TOL)
        np.testing.assert_allclose(ref.tau_ff, np.full(6, 10.0 * play), rtol=0,
                                   atol=CUBIC_Q_TOL)
    assert stream.lag == 0.0 and stream.paused_time == 0.0 and stream.rate == 1.0


def test_playback_at_the_stamps():
    rng = np.random.default_rng(SEED + 1)
    q, v, _ = _cubic(rng)
    stamps = np.arange(1, 11) * 0.25       # exact binary fractions: play hits stamps
    stream = SetpointStream(0.5)
    _feed(stream, stamps, q, v)
    for stamp in stamps[1:-1]:
        ref = stream.sample(float(stamp) + 0.5, DT)
        np.testing.assert_allclose(ref.q, q(stamp), rtol=0, atol=CUBIC_Q_TOL)
        np.testing.assert_allclose(ref.v, v(stamp), rtol=0, atol=CUBIC_V_TOL)
    assert stream.lag == 0.0


def test_a_dry_stream_slows_down_on_the_path_holds_and_resumes_smoothly():
    """A stall of the sender delays the reference but keeps it on the path, smoothly."""
    rng = np.random.default_rng(SEED + 2)
    q, v, a = _cubic(rng)
    a_max = 2.0 + 6.0            # bound on |a| of the cubic on [0, 1] (|c| <= 1)
    v_max = 3.0 * 4.0            # bound on |v|
    stream = SetpointStream(DELAY)
    first = np.arange(1, 51) * PERIOD                     # 0.004 .. 0.2 s
    _feed(stream, first, q, v)
    newest = first[-1]
    t = newest + DELAY - 2 * SLOW_DOWN_MARGIN_S
    ref = stream.sample(t, DT)
    previous_q, previous_v = ref.q.copy(), ref.v.copy()
    # Bound on the reference acceleration while slowing: |r^2 a + r' v|.
    a_bound = a_max + v_max / RATE_RAMP_S

    def check_step() -> None:
        nonlocal previous_q, previous_v
        ref = stream.sample(t, DT)
        play = t - DELAY - stream.lag
        assert play <= stream.newest_stamp
        np.testing.assert_allclose(ref.q, q(play), rtol=0, atol=CUBIC_Q_TOL)
        assert np.all(np.abs(ref.v - previous_v) <= a_bound * DT * (1 + 1e-9))
        assert np.all(np.abs(ref.q - previous_q) <= v_max * DT + RESUME_JUMP_TOL)
        previous_q, previous_v = ref.q.copy(), ref.v.copy()

    for _ in range(300):
        t += DT
        check_step()
    # Braked on the path: playback creeps towards the newest setpoint, never past it.
    assert stream.rate < 0.05 and stream.lag > 0.1
    assert np.max(np.abs(previous_v)) <= stream.rate * v_max
    assert stream.paused_time == 0.0
    # The sender comes back: the path continues from where it stopped, late by the lag.
    second = newest + np.arange(1, 101) * PERIOD
    _feed(stream, second, q, v)
    for _ in range(200):
        t += DT
        check_step()
    assert stream.rate == 1.0
    lag = stream.lag
    t += DT
    ref = stream.sample(t, DT)
    np.testing.assert_allclose(ref.q, q(t - DELAY - lag), rtol=0, atol=CUBIC_Q_TOL)
    np.testing.assert_allclose(ref.v, v(t - DELAY - lag), rtol=0, atol=CUBIC_V_TOL)


def test_out_of_order_and_replaced_setpoints_reshape_the_segment_in_use():
    stream = SetpointStream(0.0)
    zero = np.zeros(6)
    stream.push(0.0, zero, zero, None)
    stream.push(1.0, np.ones(6), zero, None)
    np.testing.assert_allclose(stream.sample(0.5, DT).q, np.full(6, 0.5))
    stream.push(0.5, np.full(6, 2.0), zero, None)           # inserted into the segment
    np.testing.assert_allclose(stream.sample(0.5, DT).q, np.full(6, 2.0))
    stream.push(0.5, np.full(6, 3.0), zero, None)           # same stamp: replaced
    np.testing.assert_allclose(stream.sample(0.5, DT).q, np.full(6, 3.0))
    np.testing.assert_allclose(stream.sample(0.75, DT).q, np.full(6, 2.0))


def test_references_are_read_only_views_and_the_stream_trims_and_clears():
    stream = SetpointStream(DELAY, horizon=0.1)
    assert stream.empty and stream.sample(0.0, DT) is None
    ramp = np.linspace(0.0, 1.0, 6)
    for k in range(200):
        stream.push(k * PERIOD, k * ramp, ramp, None)
    ref, t = None, 0.0
    for k in range(700):
        t = k * DT + 1e-6
        ref = stream.sample(t, DT)
    oldest = stream._t[0]
    assert t - DELAY - 0.1 - PERIOD <= oldest <= t - DELAY - 0.1, "older than horizon: dropped"
    with pytest.raises(ValueError):
        ref.q[0] = 1.0
    np.testing.assert_array_equal(ref.qv, ref.packed[:12])
    stream.clear()
    assert stream.empty and stream.lag == 0.0 and stream.sample(1.0, DT) is None
    hold = Reference.hold(ramp)
    np.testing.assert_array_equal(hold.q, ramp)
    np.testing.assert_array_equal(hold.packed[6:], np.zeros(18))
    with pytest.raises(ValueError):
        Reference(np.zeros(12))


def test_gains_and_watchdog():
    gains = ServoGains(15.0, 1.0)
    assert gains.kp == pytest.approx((2 * np.pi * 15.0) ** 2)
    assert gains.kd == pytest.approx(4 * np.pi * 15.0)
    watchdog = Watchdog(0.1)
    assert not watchdog.check(0.0), "starts tripped: no second trip"
    watchdog.feed(1.0)
    assert not watchdog.check(1.05)
    assert watchdog.check(1.15)
    assert not watchdog.check(2.0), "trips exactly once"
