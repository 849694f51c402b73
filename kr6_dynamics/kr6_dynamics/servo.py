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
#: Playback slows down once fewer than this many seconds of setpoints are buffered ...
SLOW_DOWN_MARGIN_S = 0.06
#: ... changing its rate by at most 1 per this many seconds (so the reference stays on
#: the path and its acceleration within bounds: a full-speed axis is braked at about
#: v_max / 0.1 s, the model's own acceleration limit).
RATE_RAMP_S = 0.1


class Reference:
    """Joint reference for the controller: q (rad), v (rad/s), a (rad/s^2), tau_ff (N*m).

    The four (6,) vectors are read-only views (not copies) of one array
    ``packed = [q; v; a; tau_ff]`` (24,); ``qv`` is its first half ``[q; v]`` (12,), so
    that a controller forms the position and velocity errors against a state ``[q; v]``
    in one operation.
    """

    __slots__ = ("packed", "q", "v", "a", "tau_ff", "qv")

    def __init__(self, packed: np.ndarray) -> None:
        if packed.shape != (4 * N_JOINTS,) or packed.dtype != np.float64:
            raise ValueError(f"packed: expected float64 ({4 * N_JOINTS},), got "
                             f"{packed.dtype} {packed.shape}")
        n = N_JOINTS
        self.packed, self.q, self.v, self.a, self.tau_ff, self.qv = (
            packed[:].view(), packed[0:n].view(), packed[n:2 * n].view(),
            packed[2 * n:3 * n].view(), packed[3 * n:].view(), packed[:2 * n].view())
        for view in (self.packed, self.q, self.v, self.a, self.tau_ff, self.qv):
            view.flags.writeable = False

    @classmethod
    def hold(cls, q: np.ndarray, tau_ff: np.ndarray | None = None) -> Reference:
        """Standing still at ``q``: zero velocity and acceleration (a copy of ``q``)."""
        packed = np.zeros(4 * N_JOINTS)
        packed[:N_JOINTS] = q
        if tau_ff is not None:
            packed[3 * N_JOINTS:] = tau_ff
        return cls(packed)


# A cubic Hermite segment in the power basis of s = (t - t0) / h, h = t1 - t0, from the
# columns c = [q0, h v0, q1, h v1, tau0, tau1]:
#     q(s) = c0 + s c1 + s^2 (-3 c0 - 2 c1 + 3 c2 - c3) + s^3 (2 c0 + c1 - 2 c2 + c3),
# h v = dq/ds, h^2 a = d^2q/ds^2 and tau_ff(s) = c4 + s (c5 - c4). Row p of each block
# gives the coefficient of s^p.
_POSITION = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [-3, -2, 3, -1, 0, 0],
                      [2, 1, -2, 1, 0, 0]], dtype=float)
_VELOCITY = np.vstack([_POSITION[1], 2 * _POSITION[2], 3 * _POSITION[3], np.zeros(6)])
_ACCELERATION = np.vstack([2 * _POSITION[2], 6 * _POSITION[3], np.zeros((2, 6))])
_FEED_FORWARD = np.array([[0, 0, 0, 0, 1, 0], [0, 0, 0, 0, -1, 1], [0] * 6, [0] * 6],
                         dtype=float)
#: Row ``4 p + m``: coefficient of s^p of output m (q, h v, h^2 a, tau_ff).
_HERMITE = np.stack([_POSITION, _VELOCITY, _ACCELERATION, _FEED_FORWARD],
                    axis=1).reshape(16, 6)


class SetpointStream:
    """Buffer of stamped setpoints, sampled by a playback clock that never runs ahead.

    ``push(stamp, q, v, tau_ff)``: a setpoint for time ``stamp`` (a stamp of 0 means
    "now": the node replaces the buffer by a hold at ``q``). ``sample(t, dt)`` returns the
    reference at simulated time ``t``; the playback time is ``t - delay - lag`` where
    ``lag`` grows while the stream is dry (paused) and is reset when the stream restarts
    after being idle.

    Between two setpoints (t0, q0, v0) and (t1, q1, v1) the reference is the cubic
    Hermite polynomial through both positions and velocities (exact for a cubic path),
    its derivatives, and tau_ff interpolated linearly. The segment's power-basis
    coefficients are computed once, when playback enters it, so a sample costs one
    (4,) @ (4, 24) product.
    """

    def __init__(self, delay: float, horizon: float = 2.0) -> None:
        self.delay = delay
        self.horizon = horizon
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._tau: list[np.ndarray] = []
        self.lag = 0.0
        self.rate = 1.0
        self.paused_time = 0.0
        self._zero = np.zeros(N_JOINTS)
        self._packed = np.zeros(4 * N_JOINTS)
        self._reference = Reference(self._packed)
        self._segment: tuple[float, float] | None = None
        self._coefficients = np.zeros((4, 4 * N_JOINTS))
        self._products = self._coefficients.reshape(16, N_JOINTS)
        self._columns = np.zeros((6, N_JOINTS))
        self._scale = np.ones(4 * N_JOINTS)
        self._basis = np.ones(4)
        self._resting: int | None = None

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()
        self._v.clear()
        self._tau.clear()
        self.lag = 0.0
        self.rate = 1.0
        self._segment = self._resting = None

    @property
    def empty(self) -> bool:
        return not self._t

    @property
    def newest_stamp(self) -> float:
        return self._t[-1] if self._t else float("-inf")

    def push(self, stamp: float, q: np.ndarray, v: np.ndarray | None,
             tau_ff: np.ndarray | None) -> None:
        """Add a setpoint; out-of-order stamps are inserted in order.

        The arrays are kept, not copied: do not modify them afterwards.
        """
        v = self._zero if v is None else v
        tau_ff = self._zero if tau_ff is None else tau_ff
        self._resting = None
        if self._t and stamp <= self._t[-1]:
            self._segment = None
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
            self._resting = None

    def _rest_at(self, k: int) -> Reference:
        """The reference standing still at setpoint k (0 or -1)."""
        if self._resting != k:
            n = N_JOINTS
            packed = self._packed
            packed[:n] = self._q[k]
            packed[n:3 * n] = 0.0
            packed[3 * n:] = self._tau[k]
            self._resting = k
        return self._reference

    def _enter_segment(self, play: float) -> None:
        """Coefficients of the segment [t_k, t_k+1] holding ``play`` (t_0 < play <= newest)."""
        times = self._t
        k = min(bisect.bisect_right(times, play), len(times) - 1) - 1
        t0, t1 = times[k], times[k + 1]
        h = t1 - t0
        columns = self._columns
        columns[0] = self._q[k]
        np.multiply(self._v[k], h, out=columns[1])
        columns[2] = self._q[k + 1]
        np.multiply(self._v[k + 1], h, out=columns[3])
        columns[4] = self._tau[k]
        columns[5] = self._tau[k + 1]
        np.matmul(_HERMITE, columns, out=self._products)
        n = N_JOINTS
        self._scale[n:2 * n] = 1.0 / h
        self._scale[2 * n:3 * n] = 1.0 / (h * h)
        self._coefficients *= self._scale
        self._segment = (t0, t1)
        self._trim(play)

    def sample(self, t: float, dt: float) -> Reference | None:
        """Reference at simulated time ``t`` (None while nothing was pushed).

        The Reference returned is the stream's own buffer, overwritten by the next call
        (read-only views: copy what must be kept).
        """
        if not self._t:
            return None
        newest = self._t[-1]
        lookahead = newest - (t - self.delay - self.lag)
        target = min(1.0, max(0.0, lookahead / SLOW_DOWN_MARGIN_S))
        step = dt / RATE_RAMP_S
        rate_dot = max(-step, min(step, target - self.rate)) / dt
        self.rate += rate_dot * dt
        self.lag += (1.0 - self.rate) * dt
        play = t - self.delay - self.lag
        if play > newest:
            # Dry: hold the newest setpoint, turning the wait into lag.
            self.paused_time += min(play - newest, dt)
            self.lag += play - newest
            self.rate = 0.0
            return self._rest_at(-1)
        if play <= self._t[0]:
            return self._rest_at(0)
        segment = self._segment
        if segment is None or not segment[0] <= play < segment[1]:
            self._enter_segment(play)
            segment = self._segment
        t0, t1 = segment
        s = (play - t0) / (t1 - t0)
        basis = self._basis
        basis[1] = s
        basis[2] = s * s
        basis[3] = s * s * s
        np.matmul(basis, self._coefficients, out=self._packed)
        if self.rate != 1.0 or rate_dot != 0.0:
            # Time-scaled playback tau(t) with rate r = dtau/dt: v = r q', a = r^2 q'' + r' q'.
            n = N_JOINTS
            v, a = self._packed[n:2 * n], self._packed[2 * n:3 * n]
            a *= self.rate * self.rate
            a += rate_dot * v
            v *= self.rate
        self._resting = None
        return self._reference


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
