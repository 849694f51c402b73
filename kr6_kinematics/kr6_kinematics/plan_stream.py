"""Windows of a motion plan for a joint_trajectory_controller (pure core of motion_server).

A window is the plan from now to ``period + lead`` ahead, sampled every ``plan.dt`` on a
grid aligned to the plan's start ``t0`` (s, the ROS clock), followed by a *braking
tail*: the plan's own path, slowed down to rest by a time warp. Windows sent on time
replace each other before their tails are reached, so the robot follows the plan at its
stamps. If the sender stalls longer than the lead, the robot runs into the tail and
slows down *along the path* (never off it) to a stop; the next window resumes from
where the tail has taken it, speeding the warp up again. A stall delays the robot but
never bends its path.

The warp maps wall time tau to plan time s(tau) with rate r = ds/dtau in [0, 1]; a
sample's velocity and acceleration follow from the plan's (chain rule)::

    q(tau) = q_p(s),   v = r v_p(s),   a = r^2 a_p(s) + (dr/dtau) v_p(s)

Rate changes follow a smoothstep over ``brake_time`` (dr/dtau continuous, zero at both
ends), so the tail is jerk-bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kr6_kinematics.motion_types import MotionPlan

#: The tail brakes from full rate to rest in this long (s; a joint at v_max decelerates
#: at up to 1.5 v_max / 0.2 s, within a_max), the resume ramp takes the same; with the
#: window lead it bounds how long the robot moves on once the windows stop.
BRAKE_TIME_S = 0.2
#: A window repeats the previous one for this long (s) before it takes over: the latest
#: it may arrive (a loaded host) without the controller's reference jumping.
ARRIVAL_MARGIN_S = 0.05


@dataclass(frozen=True)
class Window:
    """Samples at ``tau`` (N,) s (ROS clock) of plan times ``s`` (N,) with ``rate`` (N,);
    ``q, v, a`` (N, 6); ``tail`` the index where the braking tail starts (N: none, the
    plan ends inside the window); ``k0`` the grid index of the first sample and
    ``time_from_start`` (N,) s the samples' times after it (exact multiples of dt)."""

    k0: int
    time_from_start: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    rate: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tail: int

    @property
    def reaches_end(self) -> bool:
        return self.tail == len(self.tau)


def _smooth(x: np.ndarray) -> np.ndarray:
    """Smoothstep 3x^2 - 2x^3 on [0, 1] and its derivative (per unit x)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class PlanStream:
    """Cuts windows of ``plan`` starting at ROS time ``t0`` (s); see the module docstring."""

    def __init__(self, plan: MotionPlan, t0: float, period: float, lead: float,
                 brake_time: float = BRAKE_TIME_S) -> None:
        self.plan = plan
        self.t0 = t0
        self.dt = plan.dt
        self.span = int(math.ceil((period + lead) / plan.dt))
        self.brake_steps = max(2, int(math.ceil(brake_time / plan.dt)))
        self.margin_steps = int(math.ceil(ARRIVAL_MARGIN_S / plan.dt - 1e-9))
        self.last: Window | None = None
        self._ramp: tuple[int, float] | None = None     # (grid index, rate) of a resume
        self._hist_tau = np.empty(0)
        self._hist_s = np.empty(0)
        self.stalls = 0

    def _grid(self, tau: float) -> int:
        """Grid index at or before ROS time ``tau`` (s). Only for a clock reading: a
        window's own samples carry their index (``Window.k0``), since at ROS epochs
        (~1.8e9 s) ``t0 + k dt`` is off its grid point by up to 2.4e-7 s."""
        return int(math.floor((tau - self.t0) / self.dt + 1e-9))

    def _state_at(self, k: int) -> tuple[float, float, bool]:
        """(s, rate, in_tail) at grid index k from the last window."""
        w = self.last
        if w is None:
            return 0.0, 1.0, False
        i = k - w.k0
        if i >= len(w.tau):
            return float(w.s[-1]), 0.0, not w.reaches_end
        i = max(i, 0)
        return float(w.s[i]), float(w.rate[i]), i >= w.tail

    def window(self, now: float) -> Window:
        """The window to send at ROS time ``now``: from the grid point at or before now
        (or the plan's start) to ``span`` samples ahead, then the braking tail.

        Its first :data:`ARRIVAL_MARGIN_S` repeat the previous window's samples (what
        the controller runs until this one arrives, tail or not); it takes over after
        them, so a window that arrives that late never makes the reference jump.
        """
        k0 = max(0, self._grid(now))
        last = self.last
        m = 0 if last is None else min(self.margin_steps, self.span)
        k_switch = k0 + m
        s0, r0, late = self._state_at(k_switch)
        if late:
            self.stalls += 1
            self._ramp = (k_switch, r0)
        cut = self._cut(k_switch, s0, self.span + 1 - m)
        if m:
            i = np.minimum(np.arange(k0, k_switch) - last.k0, len(last.tau) - 1)
            beyond = (np.arange(k0, k_switch) - last.k0) >= len(last.tau)
            rest = beyond[:, None]
            prefix = (last.s[i], np.where(beyond, 0.0, last.rate[i]), last.q[i],
                      np.where(rest, 0.0, last.v[i]), np.where(rest, 0.0, last.a[i]))
            cut = tuple(np.concatenate([x, y]) for x, y in zip(prefix, cut[:5])) \
                + (cut[5] + m,)
        s, rates, q, v, a, tail = cut
        steps = np.arange(len(s))
        tau = self.t0 + (k0 + steps) * self.dt
        window = Window(k0, steps * self.dt, tau, s, rates, q, v, a, tail)
        self.last = window
        keep = self._hist_tau < tau[0]
        self._hist_tau = np.concatenate([self._hist_tau[keep], tau])
        self._hist_s = np.concatenate([self._hist_s[keep], s])
        return window

    def _cut(self, k0: int, s0: float, n_main: int) -> tuple:
        """(s, rate, q, v, a, tail) from grid index k0 at plan time s0: ``n_main``
        samples at the current rate (1, or the resume ramp), then the braking tail, cut
        where the plan ends."""
        duration = self.plan.duration
        rates = np.empty(n_main + self.brake_steps)
        ramp = self._ramp
        steps = np.arange(n_main)
        if ramp is None:
            rates[:n_main] = 1.0
            slope_main = np.zeros(n_main)
        else:
            k_r, r_r = ramp
            x = (k0 + steps - k_r) / self.brake_steps
            smooth, dsmooth = _smooth(x)
            rates[:n_main] = r_r + (1.0 - r_r) * smooth
            slope_main = (1.0 - r_r) * dsmooth / (self.brake_steps * self.dt)
            if k0 - k_r >= self.brake_steps:
                self._ramp = None
        r_end = rates[n_main - 1]
        x = np.arange(1, self.brake_steps + 1) / self.brake_steps
        smooth, dsmooth = _smooth(x)
        rates[n_main:] = r_end * (1.0 - smooth)
        slopes = np.concatenate([slope_main, -r_end * dsmooth / (self.brake_steps * self.dt)])
        s = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (rates[1:] + rates[:-1]) * self.dt)])
        end = np.flatnonzero(s >= duration - 1e-12)
        if end.size and end[0] < n_main:            # the plan ends in the main part
            count = tail = int(end[0]) + 1
        else:                                      # a tail (cut where the plan ends)
            count, tail = (int(end[0]) + 1 if end.size else len(s)), n_main
        s, rates, slopes = np.minimum(s[:count], duration), rates[:count], slopes[:count]
        q, v_p, a_p = self.plan.evaluate(s)
        v = v_p * rates[:, None]
        a = a_p * (rates * rates)[:, None] + v_p * slopes[:, None]
        if end.size:
            v[-1] = 0.0
            a[-1] = 0.0
        return s, rates, q, v, a, tail

    def plan_time(self, stamps: np.ndarray) -> np.ndarray:
        """Plan time (s) the windows sent so far give to ROS times ``stamps`` (s)."""
        if len(self._hist_tau) == 0:
            return np.zeros(len(stamps))
        return np.interp(stamps, self._hist_tau, self._hist_s)

    def forget_before(self, tau: float) -> None:
        """Drop the time map before ``tau`` (states older than that are folded in)."""
        keep = self._hist_tau >= tau
        if keep.sum() < len(keep):
            self._hist_tau, self._hist_s = self._hist_tau[keep], self._hist_s[keep]

    def state_at(self, tau: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(grid time >= tau, q, v, a) of the last window there: where a new plan that
        starts then must start from (its end at rest once past it)."""
        w = self.last
        k = int(math.ceil((tau - self.t0) / self.dt - 1e-9))
        i = min(max(k - w.k0, 0), len(w.tau) - 1)
        if k - w.k0 >= len(w.tau):
            return tau, w.q[-1].copy(), np.zeros(6), np.zeros(6)
        return float(w.tau[i]), w.q[i].copy(), w.v[i].copy(), w.a[i].copy()

    def done(self, now: float) -> bool:
        """True once the plan's end has been sent and reached."""
        w = self.last
        return w is not None and w.reaches_end and now >= w.tau[-1]

    def progress(self, now: float) -> float:
        """Plan time reached at ``now`` as a fraction of the duration."""
        if self.plan.duration <= 0:
            return 1.0
        return float(min(1.0, max(0.0, self.plan_time(np.array([now]))[0]
                                  / self.plan.duration)))
