"""Geometric Jacobian against finite differences and Pinocchio; singularities."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from kr6_description import default_model
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_kinematics import Kinematics, SingularityReport

SEED = 5
N_CONFIGURATIONS = 20
FD_STEP = 1e-6
FD_TOL = 1e-6
PIN_TOL = 1e-12
SINGULAR_MANIPULABILITY = 1e-12
FRAMES = ("link_2", "link_3", "link_5", "link_6", "flange", "tool0", "milling_spindle", "none")


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _finite_difference_jacobian(kin: Kinematics, q: np.ndarray, link: str) -> np.ndarray:
    J = np.zeros((6, 6))
    R = kin.forward_kinematics(q, link)[:3, :3]
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = FD_STEP
        X_plus = kin.forward_kinematics(q + dq, link)
        X_minus = kin.forward_kinematics(q - dq, link)
        J[:3, i] = (X_plus[:3, 3] - X_minus[:3, 3]) / (2 * FD_STEP)
        dR = (X_plus[:3, :3] - X_minus[:3, :3]) / (2 * FD_STEP)
        J[3:, i] = _vee(dR @ R.T)
    return J



@pytest.mark.parametrize("tool", ["none", "milling_spindle"])
def test_jacobian_matches_finite_differences(tool, random_q):
    kin = Kinematics(tool=tool)
    for q in random_q(N_CONFIGURATIONS, SEED):
        for link in FRAMES:
            np.testing.assert_allclose(kin.jacobian(q, link),
                                       _finite_difference_jacobian(kin, q, link),
                                       atol=FD_TOL, rtol=0, err_msg=link)


def test_jacobian_matches_pinocchio(random_q):
    model = default_model()
    kin = Kinematics(model, "milling_spindle")
    pin_model = build_pinocchio_model(model, "milling_spindle")
    data = pin_model.createData()
    for q in random_q(N_CONFIGURATIONS, SEED):
        pin.computeJointJacobians(pin_model, data, q)
        pin.updateFramePlacements(pin_model, data)
        for link in FRAMES:
            expected = pin.getFrameJacobian(pin_model, data, pin_model.getFrameId(link),
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(kin.jacobian(q, link), expected, atol=PIN_TOL, rtol=0,
                                       err_msg=link)


def test_batched_jacobians_match_pinocchio(random_q):
    model = default_model()
    kin = Kinematics(model, "milling_spindle")
    pin_model = build_pinocchio_model(model, "milling_spindle")
    data = pin_model.createData()
    Q = np.array(list(random_q(N_CONFIGURATIONS, SEED + 1)))
    for link in FRAMES:
        J = kin.jacobian_batch(Q, link)
        assert J.shape == (len(Q), 6, 6)
        for q, J_q in zip(Q, J):
            pin.computeJointJacobians(pin_model, data, q)
            pin.updateFramePlacements(pin_model, data)
            expected = pin.getFrameJacobian(pin_model, data, pin_model.getFrameId(link),
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J_q, expected, atol=PIN_TOL, rtol=0, err_msg=link)


def _angle(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Angles (N,) in [0, pi] between rows of u and w (N, 3)."""
    return np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.sum(u * w, axis=1))


def test_singularity_distances_match_the_geometry(random_q):
    """Wrist: |q5| to a multiple of pi; shoulder: the wrist centre (link_5) from the A1
    axis; elbow: the angle between upper arm (link_2 -> link_3) and forearm (link_3 ->
    wrist centre) to 0 or pi; each also as the batch of the scalar report."""
    kin = Kinematics()
    Q = np.array(list(random_q(N_CONFIGURATIONS, SEED + 2)))
    Q[0, 4] = 0.0
    Q[1, 2] = kin.elbow_singular_q3[1]
    distances = kin.singularity_distances(Q)
    p = {link: kin.forward_kinematics_batch(Q, link)[:, :3, 3]
         for link in ("link_2", "link_3", "link_5")}
    elbow = _angle(p["link_3"] - p["link_2"], p["link_5"] - p["link_3"])
    expected = np.column_stack([np.abs(np.arcsin(np.sin(Q[:, 4]))),
                                np.hypot(p["link_5"][:, 0], p["link_5"][:, 1]),
                                np.minimum(elbow, math.pi - elbow)])
    np.testing.assert_allclose(distances, expected, rtol=0, atol=1e-9)
    for q, row in zip(Q, distances):
        report = kin.singularities(q)
        assert (report.wrist_distance, report.shoulder_distance,
                report.elbow_distance) == tuple(row)


def test_base_link_jacobian_is_zero():
    kin = Kinematics()
    assert not np.any(kin.jacobian(np.zeros(6), "base_link"))


def _shoulder_singular_q(kin: Kinematics) -> np.ndarray:
    """A configuration with the wrist centre on the A1 axis (from the IK)."""
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.0, 1.2 - kin.model.d[5]]
    solutions = kin.inverse_kinematics(X).solutions
    assert solutions
    return solutions[0].q


def test_manipulability_vanishes_at_the_singularities():
    kin = Kinematics()
    q = np.array([0.3, -0.4, 0.5, 0.7, 0.6, -0.2])
    assert kin.manipulability(q) > 1e-3
    wrist = q.copy()
    wrist[4] = 0.0
    elbow = q.copy()
    elbow[2] = kin.elbow_singular_q3[0]
    folded = q.copy()
    folded[2] = kin.elbow_singular_q3[1]
    for singular in (wrist, elbow, folded, _shoulder_singular_q(kin)):
        assert kin.manipulability(singular) < SINGULAR_MANIPULABILITY
    J = kin.jacobian(q)
    assert kin.manipulability(q) == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)))


def test_singularity_report():
    kin = Kinematics()
    q = np.array([0.3, -0.4, 0.5, 0.7, 0.6, -0.2])
    report = kin.singularities(q)
    assert isinstance(report, SingularityReport)
    assert not report.any
    assert report.wrist_distance == pytest.approx(0.6)
    p_W = kin.forward_kinematics(q, "link_5")[:3, 3]
    assert report.shoulder_distance == pytest.approx(math.hypot(p_W[0], p_W[1]))
    assert report.elbow_distance == pytest.approx(abs(0.5 - kin.elbow_singular_q3[1]))

    wrist = q.copy()
    wrist[4] = 0.01
    report = kin.singularities(wrist)
    assert report.wrist and not report.elbow and not report.shoulder
    assert report.wrist_distance == pytest.approx(0.01)
    assert not kin.singularities(wrist, wrist_threshold=0.005).wrist

    elbow = q.copy()
    elbow[2] = kin.elbow_singular_q3[0] + 0.02
    report = kin.singularities(elbow)
    assert report.elbow and report.elbow_distance == pytest.approx(0.02)

    report = kin.singularities(_shoulder_singular_q(kin))
    assert report.shoulder and report.shoulder_distance < 1e-9


def test_elbow_singular_q3_stretches_the_arm():
    """At the stretched q3, joint 2 to wrist centre is a2 + hypot(a3, d4)."""
    kin = Kinematics()
    model = kin.model
    stretched, folded = kin.elbow_singular_q3
    assert model.q_min[2] < stretched < model.q_max[2]
    reach = model.a[1] + math.hypot(model.a[2], model.d[3])
    for q3, expected in ((stretched, reach),
                         (folded, abs(model.a[1] - math.hypot(model.a[2], model.d[3])))):
        q = np.array([0.0, 0.2, q3, 0.0, 0.0, 0.0])
        p_2 = kin.forward_kinematics(q, "link_2")[:3, 3]
        p_W = kin.forward_kinematics(q, "link_5")[:3, 3]
        assert np.linalg.norm(p_W - p_2) == pytest.approx(expected, abs=1e-12)
