"""Physics stepper of the simulated arm: end stops, saturation, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kr6_description import default_model
from kr6_dynamics.common import FixedStepIntegrator, InvalidDynamicsInputError
from kr6_dynamics.dynamics import Dynamics
from kr6_dynamics.physics import (END_STOP_MARGIN, PhysicsStepper, SimulationDivergedError,
                                  end_stop_gains)

SEED = 20261215
DT = 1e-3
FREE_FLIGHT_TOL = 1e-12     # rad, stepper without limits vs Dynamics.simulate
HOLD_DRIFT_TOL = 1e-6       # rad over 10 s
IMPACT_STEPS = 120          # 0.12 s: the impact and the rest against the stop
METHODS = ["rk4", "semi_implicit_euler"]
MODEL = default_model()


@pytest.fixture(scope="module", params=METHODS)
def stepper(request) -> PhysicsStepper:
    return PhysicsStepper(method=request.param)


def _impact_poses() -> list[np.ndarray]:
    rng = np.random.default_rng(SEED)
    stretched = np.array([0.0, -np.pi / 2, np.pi / 2, 0.0, 0.0, 0.0])
    return [np.zeros(6), stretched] + [rng.uniform(0.5 * MODEL.q_min, 0.5 * MODEL.q_max)
                                        for _ in range(2)]


def _worst_overshoot(stepper: PhysicsStepper, joint: int, side: int, pose: np.ndarray,
                     others_moving: bool, rng: np.random.Generator) -> float:
    """Drive ``joint`` into its limit at full speed and full torque; max overshoot (rad)."""
    limit = MODEL.q_max[joint] if side > 0 else MODEL.q_min[joint]
    q = pose.copy()
    q[joint] = limit - side * 2.5 * MODEL.v_max[joint] * DT
    v = rng.uniform(-MODEL.v_max, MODEL.v_max) if others_moving else np.zeros(6)
    v[joint] = side * MODEL.v_max[joint]
    stepper.reset(q, v)
    tau = np.zeros(6)
    tau[joint] = side * 10.0 * MODEL.tau_max[joint]
    worst = 0.0
    for _ in range(IMPACT_STEPS):
        stepper.step(tau)
        worst = max(worst, side * (stepper.q[joint] - limit))
    return worst


@pytest.mark.parametrize("joint", range(6))
def test_end_stop_overshoot_within_margin(stepper: PhysicsStepper, joint: int):
    rng = np.random.default_rng(SEED + joint)
    worst = 0.0
    for pose in _impact_poses():
        for side in (1, -1):
            for others_moving in (False, True):
                worst = max(worst, _worst_overshoot(stepper, joint, side, pose,
                                                    others_moving, rng))
    assert 0.0 < worst <= END_STOP_MARGIN


def test_end_stop_gains_are_documented_and_bounded():
    gains = end_stop_gains(MODEL)
    assert np.all(gains.stiffness > 1e6) and np.all(gains.damping > 1e3)
    assert np.all(gains.overshoot_bound <= END_STOP_MARGIN)
    assert np.all(gains.inertia_min <= gains.inertia_max)
    np.testing.assert_array_equal(gains.stiffness, end_stop_gains(MODEL).stiffness)


def test_end_stop_pushes_back_and_never_pulls():
    stepper = PhysicsStepper(gravity=np.zeros(3))
    q = np.zeros(6)
    q[2] = MODEL.q_max[2] + 0.5 * END_STOP_MARGIN
    stepper.reset(q)
    for _ in range(200):
        stepper.step(np.zeros(6))
    assert stepper.q[2] <= MODEL.q_max[2]
    assert stepper.v[2] <= 0.0
    torques = stepper.end_stop_torques(q, np.array([0, 0, -1e3, 0, 0, 0]))
    np.testing.assert_array_equal(torques, np.zeros(6))
    torques = stepper.end_stop_torques(q, np.zeros(6))
    assert torques[2] < 0.0 and np.count_nonzero(torques) == 1
    np.testing.assert_array_equal(stepper.end_stop_torques(np.zeros(6), np.ones(6)), np.zeros(6))


def test_torque_is_saturated():
    rng = np.random.default_rng(SEED)
    q0 = rng.uniform(0.5 * MODEL.q_min, 0.5 * MODEL.q_max)
    clipped, exact = PhysicsStepper(q0=q0), PhysicsStepper(q0=q0)
    command = 10.0 * MODEL.tau_max * np.array([1, -1, 1, -1, 1, -1])
    clipped.step(command)
    exact.step(np.clip(command, -MODEL.tau_max, MODEL.tau_max))
    np.testing.assert_array_equal(clipped.effort, MODEL.tau_max * np.sign(command))
    np.testing.assert_array_equal(clipped.q, exact.q)
    np.testing.assert_array_equal(clipped.v, exact.v)
    unsaturated = PhysicsStepper(q0=q0, saturate=False)
    unsaturated.step(command)
    np.testing.assert_array_equal(unsaturated.effort, command)


@pytest.mark.parametrize("method", METHODS)
def test_steps_are_bit_identical(method: str):
    rng = np.random.default_rng(SEED)
    commands = rng.uniform(-MODEL.tau_max, MODEL.tau_max, (400, 6))
    wrench = rng.uniform(-50.0, 50.0, 6)
    runs = []
    for _ in range(2):
        stepper = PhysicsStepper(method=method)
        states = []
        for k, tau in enumerate(commands):
            stepper.step(tau, tool_wrench=wrench if k % 2 else None)
            states.append(np.concatenate([stepper.q, stepper.v]))
        runs.append(np.array(states))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert stepper.t == pytest.approx(400 * DT)


@pytest.mark.parametrize("method", METHODS)
def test_free_flight_matches_simulate(method: str):
    dynamics = Dynamics()
    q0 = np.array([0.4, -0.9, 0.6, 0.5, 0.8, 0.3])
    tau = np.array([10.0, -50.0, 20.0, 1.0, -1.0, 0.5])
    wrench = np.array([20.0, -10.0, 30.0, 1.0, 2.0, -1.0])
    result = dynamics.simulate(q0, np.zeros(6), tau, 0.3, DT, method=method,
                               tool_wrench=wrench)
    stepper = PhysicsStepper(method=method, q0=q0, end_stops=False, saturate=False)
    for _ in range(300):
        stepper.step(tau, tool_wrench=wrench)
    np.testing.assert_allclose(stepper.q, result.q[-1], rtol=0, atol=FREE_FLIGHT_TOL)


def test_gravity_compensated_hold():
    dynamics = Dynamics()
    q0 = np.array([0.3, -0.5, 0.4, 0.2, 0.3, 0.1])
    stepper = PhysicsStepper(q0=q0)
    for _ in range(10_000):
        stepper.step(dynamics.gravity_torques(stepper.q))
    assert np.abs(stepper.q - q0).max() < HOLD_DRIFT_TOL


def test_reset_and_inputs_are_checked():
    stepper = PhysicsStepper()
    q = np.zeros(6)
    q[1] = MODEL.q_max[1] + 2.0 * END_STOP_MARGIN
    with pytest.raises(InvalidDynamicsInputError, match="^q: joint 2"):
        stepper.reset(q)
    with pytest.raises(InvalidDynamicsInputError, match="^tau:"):
        stepper.step(np.zeros(5))
    with pytest.raises(InvalidDynamicsInputError, match="^tool_wrench:"):
        stepper.step(np.zeros(6), tool_wrench=np.full(6, np.nan))
    with pytest.raises(InvalidDynamicsInputError, match="^dt:"):
        PhysicsStepper(dt=-1.0)
    with pytest.raises(InvalidDynamicsInputError, match="^method:"):
        PhysicsStepper(method="leapfrog")
    stepper.reset(np.ones(6) * 0.1, t=5.0)
    stepper.step(np.zeros(6))
    assert stepper.t == pytest.approx(5.0 + DT)


def test_divergence_leaves_state_and_raises():
    stepper = PhysicsStepper(saturate=False, end_stops=False, rotor_inertia=False)
    before = stepper.q
    with pytest.raises(SimulationDivergedError):
        stepper.step(np.full(6, 1e300))
    np.testing.assert_array_equal(stepper.q, before)
    assert stepper.t == 0.0


# --- the hot path of sim_robot: same numbers as the checked entry points -----------------

@pytest.mark.parametrize("method", METHODS)
def test_unchecked_step_and_live_views_match_step(method: str):
    rng = np.random.default_rng(SEED)
    checked, unchecked = PhysicsStepper(method=method), PhysicsStepper(method=method)
    state, effort = unchecked.state_view, unchecked.effort_view
    for k in range(600):        # random torques up to 3x the limits: stops and saturation
        tau = rng.uniform(-3.0, 3.0, 6) * MODEL.tau_max
        wrench = rng.uniform(-50.0, 50.0, 6) if k % 3 == 0 else None
        checked.step(tau, tool_wrench=wrench)
        unchecked.step_unchecked(tau, wrench)
        np.testing.assert_array_equal(state, np.concatenate([checked.q, checked.v]))
        np.testing.assert_array_equal(effort, checked.effort)
    assert unchecked.t == checked.t
    with pytest.raises(ValueError):
        state[0] = 0.0
    with pytest.raises(ValueError):
        effort[0] = 0.0
    unchecked.reset(np.full(6, 0.1))
    np.testing.assert_array_equal(state, np.r_[np.full(6, 0.1), np.zeros(6)])


def test_unchecked_step_turns_bad_torque_into_divergence():
    stepper = PhysicsStepper()
    before = stepper.q
    with pytest.raises(SimulationDivergedError):
        stepper.step_unchecked(np.full(6, np.nan))
    np.testing.assert_array_equal(stepper.q, before)
    stepper.step_unchecked(np.zeros(6))
    assert stepper.t == pytest.approx(DT)


@pytest.mark.parametrize("method", METHODS)
def test_integrator_serves_several_state_arrays(method: str):
    shared = FixedStepIntegrator(method, size=1)
    own = [FixedStepIntegrator(method, size=1) for _ in range(2)]
    xs = [np.array([1.0, 0.0]), np.array([0.0, 2.0])]
    ys = [x.copy() for x in xs]
    for _ in range(50):
        for i in range(2):
            shared.step(xs[i], lambda q, v: -q - 0.1 * v, 0.05)
            own[i].step(ys[i], lambda q, v: -q - 0.1 * v, 0.05)
    for x, y in zip(xs, ys):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("friction", [False, True])
def test_torque_function_is_inverse_dynamics(friction: bool):
    model = dataclasses.replace(MODEL, viscous_friction=np.full(6, 2e-3),
                                coulomb_friction=np.full(6, 1e-2)) if friction else MODEL
    dynamics = Dynamics(model)
    f = dynamics.torque_function()
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        q = rng.uniform(MODEL.q_min, MODEL.q_max)
        v, a = rng.uniform(-MODEL.v_max, MODEL.v_max), rng.uniform(-MODEL.a_max, MODEL.a_max)
        np.testing.assert_array_equal(f(q, v, a), dynamics.inverse_dynamics(q, v, a))
    np.testing.assert_array_equal(
        dynamics.torque_function(gravity=np.zeros(3), rotor_inertia=False)(q, v, a),
        dynamics.inverse_dynamics(q, v, a, gravity=np.zeros(3), rotor_inertia=False))


@pytest.mark.parametrize("joint", range(6))
def test_full_drive_torque_held_for_seconds_stays_within_the_end_stop_margin(joint: int):
    """Issue 11: a command far beyond the limits (full torque for 4 s, a long run-up)
    must not drive a joint past its end stop by more than the margin: the drives' speed
    limiter keeps the impact speed near v_max."""
    from kr6_dynamics.physics import SPEED_LIMIT_FULL
    stepper = PhysicsStepper(method="semi_implicit_euler")
    worst, fastest = 0.0, 0.0
    for side in (1, -1):
        q = np.array([0.0, -0.5, 0.5, 0.0, 0.5, 0.0])
        q[joint] = 0.0 if joint != 1 else -0.5
        stepper.reset(q, np.zeros(6))
        tau = np.zeros(6)
        tau[joint] = side * 10.0 * MODEL.tau_max[joint]
        limit = MODEL.q_max[joint] if side > 0 else MODEL.q_min[joint]
        for _ in range(4000):
            stepper.step(tau)
            worst = max(worst, side * (stepper.q[joint] - limit))
            fastest = max(fastest, abs(stepper.v[joint]) / MODEL.v_max[joint])
    assert 0.0 < worst <= END_STOP_MARGIN
    assert fastest <= SPEED_LIMIT_FULL * 1.01
