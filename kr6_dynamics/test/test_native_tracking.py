"""The trajectory controller's C steps (``native_steps``) against its Python loop.

sim_robot runs a step of ``TrajectoryController.reference_at`` + ``servo_steps(1)`` in C
whenever the step needs no decision of Python, and that step the Python way otherwise.
Twins -- two steppers and two controllers given the same trajectories, goals and
cancels -- one stepped the Python way only, one the way sim_robot steps, must agree bit
for bit after every step: state, reference, time, clamped references, goal outcomes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kr6_description.model import load_model
from kr6_dynamics.joint_trajectory import (PATH_TOLERANCE_VIOLATED, SUCCESSFUL, Goal,
                                           SegmentTolerances, Tolerances,
                                           TrajectoryController, TrajectoryPoints)
from kr6_dynamics.physics import PhysicsStepper

MODEL = load_model()
JOINTS = list(MODEL.joint_names)
RNG_SEED = 20261224
Q0 = np.array([0.0, -1.2, 1.5, 0.0, 0.6, 0.0])
OMEGA = 2.0 * math.pi * 15.0
GAINS = np.concatenate([np.full(6, OMEGA ** 2), np.full(6, 2.0 * OMEGA)])


class Twin:
    """A stepper and its controller; ``sim_loop``: stepped as sim_robot steps."""

    def __init__(self, sim_loop: bool, **stepper) -> None:
        self.sim_loop = sim_loop
        self.stepper = PhysicsStepper(MODEL, friction=False, q0=Q0, **stepper)
        self.ctrl = TrajectoryController(JOINTS, MODEL.q_min, MODEL.q_max, MODEL.a_max,
                                         MODEL.j_max, Q0)
        self.kernel_steps = 0

    def python_step(self) -> None:
        st = self.stepper
        ref = self.ctrl.reference_at(st.t, st.state_view)
        st.servo_steps(1, ref.qv, ref.a, ref.tau_ff, GAINS)

    def steps(self, count: int) -> None:
        while count > 0:
            if self.sim_loop and self.ctrl.active:
                done = self.ctrl.native_steps(self.stepper, count, GAINS)
                self.kernel_steps += done
                count -= done
                if count == 0:
                    return
            self.python_step()
            count -= 1


def _twins(**stepper) -> tuple[Twin, Twin]:
    return Twin(False, **stepper), Twin(True, **stepper)


def _assert_same(py: Twin, c: Twin) -> None:
    a, b = py.stepper, c.stepper
    np.testing.assert_array_equal(a.state_view, b.state_view)
    np.testing.assert_array_equal(a.effort_view, b.effort_view)
    assert a.t == b.t and a._beyond == b._beyond
    np.testing.assert_array_equal(py.ctrl.reference.packed, c.ctrl.reference.packed)
    assert py.ctrl.t == c.ctrl.t
    assert py.ctrl.clamped_steps == c.ctrl.clamped_steps
    assert py.ctrl.active == c.ctrl.active


def _run(twins: tuple[Twin, Twin], seconds: float, rng: np.random.Generator) -> None:
    """Blocks of 1-7 steps (a wake-up's batch), compared after each."""
    steps = int(round(seconds / twins[0].stepper.dt))
    while steps > 0:
        block = min(steps, int(rng.integers(1, 8)))
        for twin in twins:
            twin.steps(block)
        _assert_same(*twins)
        steps -= block


def _window(start: float | None, t: np.ndarray, q: np.ndarray, with_v: bool = True,
            with_a: bool = True) -> TrajectoryPoints:
    """Points at times t (s) from ``start`` with finite-difference v and a."""
    v = np.gradient(q, t, axis=0) if with_v else np.zeros_like(q)
    a = np.gradient(v, t, axis=0) if with_a else np.zeros_like(q)
    v[-1] = a[-1] = 0.0
    n = len(t)
    return TrajectoryPoints(start, t, q, v, a, np.full(n, with_v), np.full(n, with_a))


def _wave(t: np.ndarray, amplitude: float = 0.2, w: float = 2.0) -> np.ndarray:
    return Q0 + amplitude * np.sin(w * t)[:, None] * np.linspace(1.0, 0.5, 6)


@pytest.mark.parametrize("with_v, with_a", [(True, True), (True, False), (False, False)])
def test_a_streamed_trajectory_with_a_goal_steps_the_same(with_v, with_a):
    """Points every 4 ms over 1.5 s (chunks of segments entered by Python), a goal with
    path tolerances that hold: the same steps, the same success; most steps in C."""
    rng = np.random.default_rng(RNG_SEED)
    twins = _twins()
    t = np.arange(1, 376) * 0.004
    points = _window(None, t, _wave(t), with_v, with_a)
    goals = []
    for twin in twins:
        goal = Goal(SegmentTolerances(path=Tolerances(position=np.full(6, 0.05),
                                                      velocity=np.full(6, 0.5))))
        goals.append(goal)
        twin.ctrl.follow(points, twin.stepper.t, twin.stepper.q, twin.stepper.v, goal)
    _run(twins, 1.7, rng)
    assert goals[0].outcome == goals[1].outcome == (SUCCESSFUL, "Goal successfully reached!")
    assert twins[1].kernel_steps > 0.9 * 1500, "most steps of the trajectory ran in C"


def test_a_path_tolerance_violation_is_found_at_the_same_step():
    rng = np.random.default_rng(RNG_SEED + 1)
    twins = _twins()
    t = np.array([0.05, 0.1])
    points = _window(None, t, np.stack([Q0 + 0.3, Q0 + 0.6]))
    goals = []
    for twin in twins:
        goal = Goal(SegmentTolerances(path=Tolerances(position=np.full(6, 0.02))))
        goals.append(goal)
        twin.ctrl.follow(points, twin.stepper.t, twin.stepper.q, twin.stepper.v, goal)
    _run(twins, 0.6, rng)
    assert goals[0].outcome == goals[1].outcome
    assert goals[0].outcome[0] == PATH_TOLERANCE_VIOLATED


def test_queued_starts_preemption_and_cancel_step_the_same():
    """A window queued to start later (the kernel stops before its start), a preempting
    one, then a cancel's jerk-limited stop."""
    rng = np.random.default_rng(RNG_SEED + 2)
    twins = _twins()
    t = np.arange(1, 201) * 0.004
    for twin in twins:
        st = twin.stepper
        twin.ctrl.follow(_window(None, t, _wave(t)), st.t, st.q, st.v)
        twin.ctrl.follow(_window(0.3337, t, _wave(t + 0.3)), st.t, st.q, st.v)
    _run(twins, 0.5, rng)
    for twin in twins:
        st = twin.stepper
        twin.ctrl.follow(_window(None, t, _wave(t + 0.8, 0.1)), st.t, st.q, st.v)
    _run(twins, 0.2, rng)
    for twin in twins:
        twin.ctrl.cancel()
    _run(twins, 1.0, rng)
    assert not twins[0].ctrl.active


def test_references_beyond_the_limits_are_clamped_the_same():
    """A trajectory past q_max on A1 (as a stop from a fast motion may overshoot): each
    clamped reference counted once on both paths."""
    rng = np.random.default_rng(RNG_SEED + 3)
    twins = _twins()
    start = Q0.copy()
    start[0] = MODEL.q_max[0] - 0.01
    t = np.arange(1, 101) * 0.004
    q = np.tile(start, (100, 1))
    q[:, 0] += 0.1 * t / t[-1]
    for twin in twins:
        twin.stepper.reset(start)
        twin.ctrl.hold(start)
        twin.ctrl.follow(_window(None, t, q), twin.stepper.t, start, np.zeros(6))
    _run(twins, 0.5, rng)
    assert twins[0].ctrl.clamped_steps > 100
    assert twins[1].kernel_steps > 100


def test_random_trajectories_step_the_same():
    """Random point spacings (zero-length segments too), mixed interpolation."""
    rng = np.random.default_rng(RNG_SEED + 4)
    for trial in range(6):
        twins = _twins()
        n = int(rng.integers(2, 120))
        dt_points = rng.uniform(0.0005, 0.02, n)
        dt_points[rng.random(n) < 0.05] = 0.0
        t = np.cumsum(dt_points) + 0.001
        q = Q0 + np.cumsum(rng.uniform(-0.004, 0.004, (n, 6)), axis=0)
        v = rng.uniform(-0.2, 0.2, (n, 6))
        a = rng.uniform(-1.0, 1.0, (n, 6))
        has_v = rng.random(n) < (1.0 if trial % 2 else 0.8)
        has_a = has_v & (rng.random(n) < 0.8)
        v[-1] = a[-1] = 0.0
        points = TrajectoryPoints(None, t, q, v, a, has_v, has_a)
        for twin in twins:
            twin.ctrl.follow(points, twin.stepper.t, twin.stepper.q, twin.stepper.v)
        _run(twins, float(t[-1]) + 0.3, rng)


def test_without_the_kernel_every_step_is_python():
    twin = Twin(True, native=False)
    t = np.arange(1, 51) * 0.004
    twin.ctrl.follow(_window(None, t, _wave(t)), 0.0, Q0, np.zeros(6))
    assert twin.ctrl.native_steps(twin.stepper, 10, GAINS) == 0
    twin.steps(100)
    assert twin.kernel_steps == 0
