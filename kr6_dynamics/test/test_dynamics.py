"""Pinocchio fast path: identities between its algorithms, term split, inputs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from kr6_description import default_model
from kr6_dynamics.common import FrictionModel, InvalidDynamicsInputError
from kr6_dynamics.dynamics import Dynamics

SEED = 20261214
SAMPLES = 200
ROUND_TRIP_TOL = 1e-9       # rad/s^2
TORQUE_TOL = 1e-9           # N*m
FRICTION_MODEL = dataclasses.replace(default_model(), viscous_friction=np.full(6, 2e-3),
                                     coulomb_friction=np.full(6, 1e-2))


@pytest.fixture(scope="module")
def dynamics() -> Dynamics:
    return Dynamics(FRICTION_MODEL, "milling_spindle")


def _state(rng: np.random.Generator, model=FRICTION_MODEL):
    return (rng.uniform(model.q_min, model.q_max), rng.uniform(-model.v_max, model.v_max),
            rng.uniform(-model.a_max, model.a_max))


@pytest.mark.parametrize("rotor_inertia", [True, False])
def test_forward_dynamics_inverts_inverse_dynamics(dynamics: Dynamics, rotor_inertia: bool):
    rng = np.random.default_rng(SEED)
    for k in range(SAMPLES):
        q, v, a = _state(rng)
        wrench = rng.uniform(-100.0, 100.0, 6) if k % 2 else None
        gravity = rng.normal(size=3) * 5.0 if k % 3 == 0 else None
        tau = dynamics.inverse_dynamics(q, v, a, gravity=gravity,
                                        rotor_inertia=rotor_inertia, tool_wrench=wrench)
        a_back = dynamics.forward_dynamics(q, v, tau, gravity=gravity,
                                           rotor_inertia=rotor_inertia, tool_wrench=wrench)
        np.testing.assert_allclose(a_back, a, rtol=0, atol=ROUND_TRIP_TOL)


def test_terms_sum_to_total_and_match_pinocchio(dynamics: Dynamics):
    rng = np.random.default_rng(SEED + 1)
    model = dynamics.pinocchio_model()
    data = model.createData()
    for _ in range(SAMPLES):
        q, v, a = _state(rng)
        wrench = rng.uniform(-100.0, 100.0, 6)
        r = dynamics.inverse_dynamics_terms(q, v, a, tool_wrench=wrench)
        total = r.inertial + r.coriolis + r.gravity + r.friction + r.tool
        np.testing.assert_allclose(r.tau, total, rtol=0, atol=TORQUE_TOL)
        np.testing.assert_allclose(r.tau, dynamics.inverse_dynamics(q, v, a, tool_wrench=wrench),
                                   rtol=0, atol=TORQUE_TOL)
        np.testing.assert_allclose(r.mass_matrix, pin.crba(model, data, q), rtol=0, atol=0)
        C = pin.computeCoriolisMatrix(model, data, q, v)
        np.testing.assert_allclose(r.coriolis, C @ v, rtol=0, atol=TORQUE_TOL)
        np.testing.assert_allclose(r.coriolis, dynamics.coriolis_torques(q, v), rtol=0,
                                   atol=TORQUE_TOL)
        np.testing.assert_allclose(r.gravity, dynamics.gravity_torques(q), rtol=0,
                                   atol=TORQUE_TOL)
        np.testing.assert_allclose(r.friction, dynamics.friction_torques(v), rtol=0, atol=0)
        np.testing.assert_allclose(r.tool, -dynamics.tool_jacobian(q).T @ wrench, rtol=0,
                                   atol=TORQUE_TOL)
        assert not r.tau.flags.writeable


def test_terms_switched_off_are_zero(dynamics: Dynamics):
    q, v, a = _state(np.random.default_rng(SEED + 2))
    r = dynamics.inverse_dynamics_terms(q, v, a, friction=False, rotor_inertia=False)
    np.testing.assert_array_equal(r.friction, np.zeros(6))
    np.testing.assert_array_equal(r.tool, np.zeros(6))
    np.testing.assert_allclose(r.mass_matrix, dynamics.mass_matrix(q, rotor_inertia=False))
    np.testing.assert_allclose(
        r.tau, dynamics.inverse_dynamics(q, v, a, friction=False, rotor_inertia=False),
        rtol=0, atol=TORQUE_TOL)


def test_friction_law_and_no_coulomb_at_rest():
    model = FRICTION_MODEL
    friction = FrictionModel.from_model(model)
    v = np.array([0.5, -0.5, 0.0, 2.0, -0.0, -3.0])
    expected = model.gear_ratio * model.viscous_friction * v + \
        np.abs(model.gear_ratio) * model.coulomb_friction * np.sign(v)
    np.testing.assert_array_equal(friction.torques(v), expected)
    assert friction.torques(v)[2] == 0.0 and friction.torques(v)[4] == 0.0
    assert FrictionModel.from_model(default_model()).is_zero
    assert not friction.is_zero


def test_gravity_is_switched_and_restored(dynamics: Dynamics):
    q, v, a = _state(np.random.default_rng(SEED + 3))
    physical = dynamics.inverse_dynamics(q, v, a)
    zero_g = dynamics.inverse_dynamics(q, v, a, gravity=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(physical - zero_g, dynamics.gravity_torques(q), rtol=0,
                               atol=TORQUE_TOL)
    np.testing.assert_array_equal(dynamics.inverse_dynamics(q, v, a), physical)
    flipped = dynamics.gravity_torques(q, gravity=-np.asarray(default_model().gravity))
    np.testing.assert_allclose(flipped, -dynamics.gravity_torques(q), rtol=0, atol=TORQUE_TOL)


def test_results_do_not_alias_scratch(dynamics: Dynamics):
    q, v, a = _state(np.random.default_rng(SEED + 4))
    first = dynamics.inverse_dynamics(q, v, a)
    kept = first.copy()
    dynamics.inverse_dynamics(q + 0.1, v, a)
    np.testing.assert_array_equal(first, kept)
    M = dynamics.mass_matrix(q)
    M_kept = M.copy()
    dynamics.mass_matrix(q + 0.1)
    np.testing.assert_array_equal(M, M_kept)


def test_energy_helpers(dynamics: Dynamics):
    q, v, _ = _state(np.random.default_rng(SEED + 5))
    M = dynamics.mass_matrix(q)
    assert dynamics.kinetic_energy(q, v) == pytest.approx(0.5 * v @ M @ v, rel=1e-12)
    model = default_model()
    com_height = 0.675
    assert dynamics.potential_energy(np.zeros(6)) > model.masses.sum() * 9.81 * com_height * 0.5


@pytest.mark.parametrize("call, argument", [
    (lambda d: d.inverse_dynamics(np.zeros(5), np.zeros(6), np.zeros(6)), "q"),
    (lambda d: d.inverse_dynamics(np.zeros(6), np.full(6, np.nan), np.zeros(6)), "v"),
    (lambda d: d.inverse_dynamics(np.zeros(6), np.zeros(6), [0, 0, math.inf, 0, 0, 0]), "a"),
    (lambda d: d.inverse_dynamics(np.zeros(6), np.zeros(6), np.zeros(6), gravity=[0, 9.81]),
     "gravity"),
    (lambda d: d.inverse_dynamics(np.zeros(6), np.zeros(6), np.zeros(6),
                                  gravity=[0, np.nan, 9.81]), "gravity"),
    (lambda d: d.inverse_dynamics(np.zeros(6), np.zeros(6), np.zeros(6),
                                  tool_wrench=np.zeros(3)), "tool_wrench"),
    (lambda d: d.inverse_dynamics(np.full(6, np.nan), np.zeros(6), np.zeros(6)), "q"),
    (lambda d: d.inverse_dynamics(np.zeros((6, 1)), np.zeros(6), np.zeros(6)), "q"),
    (lambda d: d.inverse_dynamics(["a"] * 6, np.zeros(6), np.zeros(6)), "q"),
    (lambda d: d.forward_dynamics(np.zeros(6), np.zeros(6), [1, 2, 3]), "tau"),
    (lambda d: d.forward_dynamics(np.zeros(6), np.zeros(6), np.full(6, np.inf)), "tau"),
    (lambda d: d.forward_dynamics(np.zeros(6), np.zeros(6), np.zeros(6),
                                  tool_wrench=np.full(6, np.nan)), "tool_wrench"),
    (lambda d: d.mass_matrix(np.full(6, np.inf)), "q"),
    (lambda d: d.gravity_torques(np.zeros(6), gravity="down"), "gravity"),
    (lambda d: d.coriolis_torques(np.zeros(6), np.zeros(7)), "v"),
    (lambda d: d.friction_torques(np.zeros(2)), "v"),
    (lambda d: d.inverse_dynamics_terms(np.zeros(6), np.zeros(6), np.zeros(4)), "a"),
])
def test_bad_input_raises_naming_the_argument(dynamics: Dynamics, call, argument: str):
    with pytest.raises(InvalidDynamicsInputError, match=f"^{argument}:"):
        call(dynamics)
    assert issubclass(InvalidDynamicsInputError, ValueError)


def test_fast_path_accepts_lists_and_leaves_inputs_alone(dynamics: Dynamics):
    q, v, a = _state(np.random.default_rng(SEED + 6))
    copies = [x.copy() for x in (q, v, a)]
    tau = dynamics.inverse_dynamics(list(q), tuple(v), a)
    np.testing.assert_array_equal(tau, dynamics.inverse_dynamics(q, v, a))
    for x, kept in zip((q, v, a), copies):
        np.testing.assert_array_equal(x, kept)
