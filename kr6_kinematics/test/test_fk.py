"""Forward kinematics: the thesis matrix, every frame against Pinocchio, input errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_kinematics import (InvalidJointStateError, Kinematics, UnknownLinkError,
                            UnsupportedModelError)

SEED = 3
N_CONFIGURATIONS = 1000
FRAME_TOL = 1e-12
THESIS_DECIMALS = 4
Q_THESIS = np.array([0.5, -0.5, math.pi / 6, 0.1, 0.1, 0.1])
#: Flange pose at Q_THESIS printed in the thesis (4 decimals).
X_THESIS = np.array([[0.0123, 0.4827, 0.8757, 0.6299],
                     [0.2326, -0.8531, 0.4670, 0.3428],
                     [0.9725, 0.1979, -0.1228, 1.2068],
                     [0.0, 0.0, 0.0, 1.0]])




def test_thesis_matrix(kin):
    np.testing.assert_array_almost_equal(kin.forward_kinematics(Q_THESIS, "flange"), X_THESIS,
                                         decimal=THESIS_DECIMALS)
    np.testing.assert_array_almost_equal(kin.forward_kinematics(Q_THESIS), X_THESIS,
                                         decimal=THESIS_DECIMALS)
    np.testing.assert_array_almost_equal(kin.forward_kinematics(list(Q_THESIS)), X_THESIS,
                                         decimal=THESIS_DECIMALS)


@pytest.mark.parametrize("tool", ["none", "milling_spindle"])
def test_every_frame_matches_pinocchio(tool, random_q):
    model = default_model()
    kin = Kinematics(model, tool)
    pin_model = build_pinocchio_model(model, tool)
    data = pin_model.createData()
    Q = random_q(N_CONFIGURATIONS, SEED)
    batches = {name: kin.forward_kinematics_batch(Q, name) for name in kin.frame_names}
    for k, q in enumerate(Q):
        pin.framesForwardKinematics(pin_model, data, q)
        for name in kin.frame_names:
            expected = data.oMf[pin_model.getFrameId(name)].homogeneous
            np.testing.assert_allclose(kin.forward_kinematics(q, name), expected,
                                       atol=FRAME_TOL, rtol=0, err_msg=name)
            np.testing.assert_allclose(batches[name][k], expected, atol=FRAME_TOL, rtol=0,
                                       err_msg=name)


def test_flange_is_the_dh_chain(kin, random_q):
    Q = random_q(200, SEED)
    np.testing.assert_allclose(kin.forward_kinematics_batch(Q, "flange"),
                               dh_chain(kin.model, Q)[:, 5], atol=FRAME_TOL, rtol=0)


def test_batch_handles_block_boundaries_and_empty(kin, random_q):
    Q = random_q(4096 + 3, SEED)
    X = kin.forward_kinematics_batch(Q)
    assert X.shape == (4099, 4, 4)
    np.testing.assert_allclose(X[-1], kin.forward_kinematics(Q[-1]), atol=FRAME_TOL, rtol=0)
    assert kin.forward_kinematics_batch(np.zeros((0, 6))).shape == (0, 4, 4)


def test_unknown_link_lists_the_valid_names(kin):
    with pytest.raises(UnknownLinkError) as info:
        kin.forward_kinematics(Q_THESIS, "link_7")
    assert isinstance(info.value, KeyError)
    message = str(info.value)
    assert "link_7" in message
    for name in kin.frame_names:
        assert name in message
    with pytest.raises(UnknownLinkError):
        kin.forward_kinematics_batch(Q_THESIS[None], "world")


@pytest.mark.parametrize("q", [np.zeros(5), np.zeros((6, 1)), [0, 0, 0, 0, 0, math.nan],
                               [0, 0, math.inf, 0, 0, 0], ["a"] * 6])
def test_invalid_joint_state(kin, q):
    with pytest.raises(InvalidJointStateError):
        kin.forward_kinematics(q)


def test_invalid_joint_batch(kin):
    with pytest.raises(InvalidJointStateError, match="shape"):
        kin.forward_kinematics_batch(np.zeros(6))
    bad = np.zeros((3, 6))
    bad[1, 2] = math.nan
    with pytest.raises(InvalidJointStateError, match="NaN"):
        kin.forward_kinematics_batch(bad)


def test_unsupported_model_is_rejected():
    model = default_model()
    alpha = model.alpha.copy()
    alpha[2] = 0.0
    with pytest.raises(UnsupportedModelError, match="alpha"):
        Kinematics(replace(model, alpha=alpha))
    d = model.d.copy()
    d[1] = 0.1
    with pytest.raises(UnsupportedModelError, match="d2"):
        Kinematics(replace(model, d=d))
