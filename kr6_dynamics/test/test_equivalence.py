"""RNE (written out) = Euler-Lagrange (written out) = Pinocchio, and the thesis torques."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from kr6_description import RobotModel, default_model
from kr6_dynamics.dynamics import Dynamics
from kr6_dynamics.lagrange import (lagrange_inverse_dynamics, lagrange_mass_matrix,
                                   lagrange_terms, pseudo_inertia, tool_jacobian)
from kr6_dynamics.rne import rne_inverse_dynamics

SEED = 20261213
SAMPLES = 1000
TORQUE_TOL = 1e-9           # N*m, between formulations
MASS_MATRIX_TOL = 1e-10     # kg*m^2
JACOBIAN_TOL = 1e-12        # m/rad and rad/rad
INTEGRAL_TOL = 1e-12        # kg*m^2 per kg of the body, rounding of the sums
POINTS = 200                # point masses of a test body
PRINTED_DECIMALS_TOL = 0.5e-4   # N*m, the thesis prints 4 decimals
#: Thesis §4.13 / §5.3.2 (ARTE inversedynamic, gravity argument [0, 0, +9.81]).
THESIS_Q1 = np.zeros(6)
THESIS_Q2 = np.array([0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0])
THESIS_TAU_Q1 = np.array([0.0, 87.3335, 85.7443, 0.0, 2.1631, 0.0])
THESIS_TAU_Q2 = np.array([0.0, 446.0656, 85.7443, 0.0, 2.1631, 0.0])
THESIS_GRAVITY = np.array([0.0, 0.0, 9.81])


def _general_model(seed: int) -> RobotModel:
    """The KR 6-2 with products of inertia, off-axis centres of mass and friction."""
    model = default_model()
    rng = np.random.default_rng(seed)
    inertia = []
    for tensor in model.inertia:
        A = rng.normal(scale=0.05, size=(3, 3))
        inertia.append(tensor + A @ A.T)
    return dataclasses.replace(
        model,
        inertia=np.array(inertia),
        com=model.com + rng.normal(scale=0.03, size=(6, 3)),
        viscous_friction=np.full(6, 2e-3),
        coulomb_friction=np.full(6, 1e-2),
    )


MODELS = {
    "shipped": (default_model(), None),
    "friction_products_spindle": (_general_model(SEED), "milling_spindle"),
}


def _samples(model: RobotModel, seed: int):
    rng = np.random.default_rng(seed)
    for k in range(SAMPLES):
        q = rng.uniform(model.q_min, model.q_max)
        v = rng.uniform(-model.v_max, model.v_max)
        a = rng.uniform(-model.a_max, model.a_max)
        wrench = None if k % 4 == 0 else np.concatenate(
            [rng.uniform(-200.0, 200.0, 3), rng.uniform(-30.0, 30.0, 3)])
        yield q, v, a, wrench


@pytest.mark.parametrize("rotor_inertia", [True, False])
@pytest.mark.parametrize("name", sorted(MODELS))
def test_three_formulations_agree(name: str, rotor_inertia: bool):
    model, tool = MODELS[name]
    dynamics = Dynamics(model, tool)
    worst_rne = worst_lagrange = 0.0
    for q, v, a, wrench in _samples(model, SEED + rotor_inertia):
        tau = dynamics.inverse_dynamics(q, v, a, rotor_inertia=rotor_inertia,
                                        tool_wrench=wrench)
        tau_rne = rne_inverse_dynamics(model, q, v, a, rotor_inertia=rotor_inertia,
                                       tool_wrench=wrench, tool=tool)
        tau_lagrange = lagrange_inverse_dynamics(model, q, v, a, rotor_inertia=rotor_inertia,
                                                 tool_wrench=wrench, tool=tool)
        worst_rne = max(worst_rne, float(np.abs(tau_rne - tau).max()))
        worst_lagrange = max(worst_lagrange, float(np.abs(tau_lagrange - tau).max()))
    assert worst_rne <= TORQUE_TOL
    assert worst_lagrange <= TORQUE_TOL


def test_friction_terms_are_in_every_formulation():
    model, tool = MODELS["friction_products_spindle"]
    dynamics = Dynamics(model, tool)
    q, v, a, _ = next(_samples(model, SEED))
    expected = model.gear_ratio * model.viscous_friction * v + \
        np.abs(model.gear_ratio) * model.coulomb_friction * np.sign(v)
    assert np.abs(expected).min() > 1.0
    for with_friction in (rne_inverse_dynamics, lagrange_inverse_dynamics):
        difference = (with_friction(model, q, v, a, tool=tool)
                      - with_friction(model, q, v, a, friction=False, tool=tool))
        np.testing.assert_allclose(difference, expected, rtol=0, atol=TORQUE_TOL)
    difference = dynamics.inverse_dynamics(q, v, a) - dynamics.inverse_dynamics(
        q, v, a, friction=False)
    np.testing.assert_allclose(difference, expected, rtol=0, atol=TORQUE_TOL)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_mass_matrix_spd_equals_crba_and_lagrange(name: str):
    model, tool = MODELS[name]
    dynamics = Dynamics(model, tool)
    rng = np.random.default_rng(SEED)
    for _ in range(100):
        q = rng.uniform(model.q_min, model.q_max)
        for rotor_inertia in (True, False):
            M = dynamics.mass_matrix(q, rotor_inertia)
            np.testing.assert_array_equal(M, M.T)
            assert np.linalg.eigvalsh(M).min() > 0.0
            np.testing.assert_allclose(lagrange_mass_matrix(model, q, rotor_inertia), M,
                                       rtol=0, atol=MASS_MATRIX_TOL)
        np.testing.assert_allclose(M + np.diag(model.armature),
                                   dynamics.mass_matrix(q, True), rtol=0, atol=1e-12)


def test_lagrange_terms_match_pinocchio_split():
    model, tool = MODELS["friction_products_spindle"]
    dynamics = Dynamics(model, tool)
    rng = np.random.default_rng(SEED + 7)
    for _ in range(50):
        q = rng.uniform(model.q_min, model.q_max)
        v = rng.uniform(-model.v_max, model.v_max)
        terms = lagrange_terms(model, q, v)
        np.testing.assert_allclose(terms.h, dynamics.coriolis_torques(q, v), rtol=0,
                                   atol=TORQUE_TOL)
        np.testing.assert_allclose(terms.c, dynamics.gravity_torques(q), rtol=0,
                                   atol=TORQUE_TOL)
        np.testing.assert_allclose(tool_jacobian(model, q, tool), dynamics.tool_jacobian(q),
                                   rtol=0, atol=JACOBIAN_TOL)


def _point_body(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Point masses m_k (K,) kg at r_k (K, 3) m in the link frame: a body to integrate."""
    rng = np.random.default_rng(seed)
    r = rng.normal(loc=rng.normal(scale=0.2, size=3), scale=0.1, size=(POINTS, 3))
    return rng.uniform(0.1, 1.0, POINTS), r


def test_pseudo_inertia_equals_the_integral_over_the_body():
    """J = sum m_k [r_k; 1][r_k; 1]^T (thesis eq. 3.52 as the integral it is), with the
    mass, centre of mass and tensor about it computed from the same points; the tensor
    about the origin also against Pinocchio's spatial inertia."""
    for seed in range(SEED, SEED + 5):
        m, r = _point_body(seed)
        mass = float(m.sum())
        com = m @ r / mass
        rho = r - com
        inertia_com = np.einsum("k,kij->ij", m, np.einsum("ka,ka->k", rho, rho)[:, None, None]
                                * np.eye(3) - rho[:, :, None] * rho[:, None, :])
        r_h = np.column_stack([r, np.ones(POINTS)])
        expected = np.einsum("k,ki,kj->ij", m, r_h, r_h)
        J = pseudo_inertia(mass, com, inertia_com)
        np.testing.assert_allclose(J, expected, rtol=0, atol=INTEGRAL_TOL * mass)
        I_o = pin.Inertia(mass, com, inertia_com).matrix()[3:, 3:]
        np.testing.assert_allclose(J[:3, :3], 0.5 * np.trace(I_o) * np.eye(3) - I_o,
                                   rtol=0, atol=INTEGRAL_TOL * mass)


@pytest.mark.parametrize("q, expected", [(THESIS_Q1, THESIS_TAU_Q1),
                                         (THESIS_Q2, THESIS_TAU_Q2)])
def test_thesis_static_torques_by_all_formulations(q: np.ndarray, expected: np.ndarray):
    model = default_model()
    dynamics = Dynamics(model)
    zero = np.zeros(6)
    for gravity, sign in ((THESIS_GRAVITY, 1.0), (None, -1.0)):
        results = [
            dynamics.inverse_dynamics(q, zero, zero, gravity=gravity),
            dynamics.gravity_torques(q, gravity=gravity),
            rne_inverse_dynamics(model, q, zero, zero, gravity=gravity),
            lagrange_inverse_dynamics(model, q, zero, zero, gravity=gravity),
        ]
        for tau in results:
            np.testing.assert_allclose(tau, sign * expected, rtol=0, atol=PRINTED_DECIMALS_TOL)


def test_reference_formulations_do_not_import_pinocchio():
    """rne and lagrange check the Pinocchio path, so they must not be built on it."""
    code = ("import sys, kr6_dynamics.rne, kr6_dynamics.lagrange; "
            "assert 'pinocchio' not in sys.modules, 'pinocchio imported'; "
            "assert 'kr6_dynamics.dynamics' not in sys.modules, 'dynamics imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
