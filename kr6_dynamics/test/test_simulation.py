"""Fixed-step simulation: energy, the thesis forward-dynamics run, gravity hold."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kr6_dynamics.common import FixedStepIntegrator, InvalidDynamicsInputError
from kr6_dynamics.dynamics import Dynamics

DT = 1e-3                   # s, the 1 kHz of the simulated robot
ENERGY_REL_TOL = 1e-4       # of the largest kinetic energy reached
THESIS_TRAJECTORY_TOL = 1e-6    # rad
HOLD_DRIFT_TOL = 1e-6       # rad over HOLD_TIME
HOLD_TIME = 10.0            # s
RELEASE_POSE = np.array([0.4, -0.9, 0.6, 0.5, 0.8, 0.3])
#: Thesis appendix B5: from rest at q = 0 under tau = [0 200 1 1 1 1] N*m for 0.5 s.
THESIS_TAU = np.array([0.0, 200.0, 1.0, 1.0, 1.0, 1.0])
THESIS_DURATION = 0.5


@pytest.fixture(scope="module")
def dynamics() -> Dynamics:
    return Dynamics()


@pytest.mark.parametrize("rotor_inertia", [True, False])
def test_free_arm_keeps_its_energy(dynamics: Dynamics, rotor_inertia: bool):
    result = dynamics.simulate(RELEASE_POSE, np.zeros(6), np.zeros(6), 2.0, DT,
                               friction=False, rotor_inertia=rotor_inertia)
    kinetic = np.array([dynamics.kinetic_energy(q, v, rotor_inertia)
                        for q, v in zip(result.q, result.v)])
    energy = kinetic + np.array([dynamics.potential_energy(q) for q in result.q])
    assert kinetic.max() > 100.0, "the arm must really fall"
    assert np.abs(energy - energy[0]).max() <= ENERGY_REL_TOL * kinetic.max()


def test_thesis_forward_dynamics_matches_scipy(dynamics: Dynamics):
    result = dynamics.simulate(np.zeros(6), np.zeros(6), THESIS_TAU, THESIS_DURATION, DT,
                               method="rk4", rotor_inertia=False, friction=False)
    f = dynamics.acceleration_function(rotor_inertia=False, friction=False)
    reference = solve_ivp(lambda t, x: np.concatenate([x[6:], f(x[:6], x[6:], THESIS_TAU)]),
                          (0.0, THESIS_DURATION), np.zeros(12), method="DOP853", rtol=1e-10,
                          atol=1e-12, t_eval=result.t)
    assert reference.success
    assert result.t[-1] == pytest.approx(THESIS_DURATION)
    np.testing.assert_allclose(result.q, reference.y[:6].T, rtol=0, atol=THESIS_TRAJECTORY_TOL)
    assert result.q[-1, 1] > 1.0, "joint 2 swings up under 200 N*m"


def test_semi_implicit_euler_converges_to_rk4(dynamics: Dynamics):
    reference = dynamics.simulate(RELEASE_POSE, np.zeros(6), np.zeros(6), 0.2, DT)
    errors = []
    for dt in (DT, DT / 2):
        coarse = dynamics.simulate(RELEASE_POSE, np.zeros(6), np.zeros(6), 0.2, dt,
                                   method="semi_implicit_euler")
        errors.append(np.abs(coarse.q[-1] - reference.q[-1]).max())
    assert errors[1] < 0.6 * errors[0]
    assert errors[0] < 1e-3


@pytest.mark.parametrize("method", ["rk4", "semi_implicit_euler"])
def test_gravity_compensated_hold_does_not_drift(dynamics: Dynamics, method: str):
    result = dynamics.simulate(RELEASE_POSE, np.zeros(6),
                               lambda t, q, v: dynamics.gravity_torques(q), HOLD_TIME, DT,
                               method=method)
    assert result.t[-1] == pytest.approx(HOLD_TIME)
    assert np.abs(result.q - RELEASE_POSE).max() < HOLD_DRIFT_TOL
    np.testing.assert_allclose(result.tau[0], dynamics.gravity_torques(RELEASE_POSE))


def test_simulation_result_shapes_and_held_torque(dynamics: Dynamics):
    seen = []

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        seen.append(t)
        return np.full(6, t)

    result = dynamics.simulate(np.zeros(6), np.zeros(6), torque, 0.01, DT)
    assert result.t.shape == (11,) and result.q.shape == (11, 6)
    assert result.v.shape == (11, 6) and result.tau.shape == (10, 6)
    np.testing.assert_allclose(seen, result.t[:-1])
    np.testing.assert_allclose(result.tau[:, 0], result.t[:-1])


def test_simulation_is_deterministic(dynamics: Dynamics):
    runs = [dynamics.simulate(RELEASE_POSE, np.zeros(6), THESIS_TAU, 0.1, DT) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    np.testing.assert_array_equal(runs[0].v, runs[1].v)


@pytest.mark.parametrize("kwargs, argument", [
    ({"dt": 0.0}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"duration": -1.0}, "duration"),
    ({"method": "euler"}, "method"),
    ({"torque": np.zeros(3)}, "torque"),
    ({"torque": lambda t, q, v: np.zeros(2)}, r"torque\(t, q, v\)"),
    ({"q0": np.zeros(2)}, "q0"),
])
def test_bad_simulation_input(dynamics: Dynamics, kwargs: dict, argument: str):
    call = {"q0": np.zeros(6), "v0": np.zeros(6), "torque": np.zeros(6), "duration": 0.01,
            "dt": DT}
    call.update(kwargs)
    with pytest.raises(InvalidDynamicsInputError, match=f"^{argument}:"):
        dynamics.simulate(**call)


def test_rk4_is_fourth_order_on_an_oscillator():
    integrator = FixedStepIntegrator("rk4", size=1)
    errors = []
    for h in (0.1, 0.05):
        x = np.array([1.0, 0.0])
        for _ in range(round(1.0 / h)):
            integrator.step(x, lambda q, v: -q, h)
        errors.append(abs(x[0] - np.cos(1.0)))
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_torque_callback_cannot_change_the_simulated_gravity(dynamics: Dynamics):
    up = np.array([0.0, 0.0, 9.81])
    held = dynamics.simulate(RELEASE_POSE, np.zeros(6),
                             lambda t, q, v: dynamics.gravity_torques(q, gravity=up), 0.5, DT,
                             gravity=up)
    assert np.abs(held.q - RELEASE_POSE).max() < HOLD_DRIFT_TOL
    interfering = dynamics.simulate(RELEASE_POSE, np.zeros(6),
                                    lambda t, q, v: 0.0 * dynamics.gravity_torques(q), 0.5, DT,
                                    gravity=np.zeros(3))
    np.testing.assert_array_equal(interfering.q[-1], RELEASE_POSE)
