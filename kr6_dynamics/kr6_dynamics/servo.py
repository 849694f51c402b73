"""The simulated robot's servo drive: setpoint stream, computed-torque control, watchdog.

Pure core of ``sim_robot`` (no rclpy). Times are seconds on the simulated robot's
clock; joint vectors (6,) in joint_a1..joint_a6 order (rad, rad/s, rad/s^2, N*m).

Stamped setpoints are played back ``delay`` seconds behind their stamps and
interpolated (cubic Hermite on position and velocity). If the stream runs dry — the
sender stalled — playback *pauses* at the newest setpoint instead of extrapolating, and
resumes from there when setpoints arrive again: a stall delays the robot but never
bends its path.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

N_JOINTS = 6


@dataclass(frozen=True)
class Reference:
    """Joint reference for the controller: q (rad), v (rad/s), a (rad/s^2), tau_ff (N*m)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau_ff: np.ndarray


class SetpointStream:
    """Buffer of stamped setpoints, sampled by a playback clock that never runs ahead.

    ``push(stamp, q, v, tau_ff)``: a setpoint for time ``stamp`` (a stamp of 0 means
    "now": the node replaces the buffer by a hold at ``q``). ``sample(t, dt)`` returns the
    reference at simulated time ``t``; the playback time is ``t - delay - lag`` where
    ``lag`` grows while the stream is dry (paused) and is reset when the stream restarts
    after being idle.
    """

    def __init__(self, delay: float, horizon: float = 2.0) -> None:
        self.delay = delay
        self.horizon = horizon
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._tau: list[np.ndarray] = []
        self.lag = 0.0
        self.paused_time = 0.0
        self._zero = np.zeros(N_JOINTS)

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()
        self._v.clear()
        self._tau.clear()
        self.lag = 0.0

    @property
    def empty(self) -> bool:
        return not self._t

    @property
    def newest_stamp(self) -> float:
        return self._t[-1] if self._t else float("-inf")

    def push(self, stamp: float, q: np.ndarray, v: np.ndarray | None,
             tau_ff: np.ndarray | None) -> None:
        """Add a setpoint; out-of-order stamps are inserted in order."""
        v = self._zero if v is None else v
        tau_ff = self._zero if tau_ff is None else tau_ff
        if self._t and stamp <= self._t[-1]:
            k = bisect.bisect_left(self._t, stamp)
            if k < len(self._t) and self._t[k] == stamp:
                self._q[k], self._v[k], self._tau[k] = q, v, tau_ff
                return
            self._t.insert(k, stamp)
            self._q.insert(k, q)
            self._v.insert(k, v)
            self._tau.insert(k, tau_ff)
            return
        self._t.append(stamp)
        self._q.append(q)
        self._v.append(v)
        self._tau.append(tau_ff)

    def _trim(self, play: float) -> None:
        k = bisect.bisect_right(self._t, play - self.horizon)
        if k > 1:
            del self._t[:k - 1], self._q[:k - 1], self._v[:k - 1], self._tau[:k - 1]

    def sample(self, t: float, dt: float) -> Reference | None:
        """Reference at simulated time ``t`` (None while nothing was pushed)."""
        if not self._t:
            return None
        play = t - self.delay - self.lag
        newest = self._t[-1]
        if play > newest:
            # Dry: pause at the newest setpoint, turning the wait into lag.
            self.paused_time += min(play - newest, dt)
            self.lag += play - newest
            return Reference(self._q[-1], self._zero, self._zero, self._tau[-1])
        if play <= self._t[0]:
            return Reference(self._q[0], self._zero, self._zero, self._tau[0])
        k = bisect.bisect_right(self._t, play) - 1
        t0, t1 = self._t[k], self._t[k + 1]
        h = t1 - t0
        s = (play - t0) / h
        q0, q1, v0, v1 = self._q[k], self._q[k + 1], self._v[k], self._v[k + 1]
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
        q = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
        d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
        v = (d00 * q0 + d01 * q1) / h + d10 * v0 + d11 * v1
        e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        a = (e00 * q0 + e01 * q1) / (h * h) + (e10 * v0 + e11 * v1) / h
        tau = self._tau[k] + s * (self._tau[k + 1] - self._tau[k])
        self._trim(play)
        return Reference(q, v, a, tau)


@dataclass(frozen=True)
class ServoGains:
    """Computed-torque PD gains from a closed-loop bandwidth (Hz) and damping ratio."""

    bandwidth_hz: float = 15.0
    damping: float = 1.0

    @property
    def kp(self) -> float:
        """Position gain (1/s^2)."""
        return (2 * np.pi * self.bandwidth_hz) ** 2

    @property
    def kd(self) -> float:
        """Velocity gain (1/s)."""
        return 2 * self.damping * 2 * np.pi * self.bandwidth_hz


class Watchdog:
    """True when no command arrived for ``timeout`` seconds (simulated time)."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.last_command = float("-inf")
        self.tripped = True

    def feed(self, t: float) -> None:
        self.last_command = t
        self.tripped = False

    def check(self, t: float) -> bool:
        """Returns True exactly once, when the watchdog trips."""
        if not self.tripped and t - self.last_command > self.timeout:
            self.tripped = True
            return True
        return False
