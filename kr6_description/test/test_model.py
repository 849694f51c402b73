"""Loader, parameter file and derived-model tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from kr6_description import ParameterFileError, default_model, load_model, model_from_dict
from kr6_description.dh import dh_chain
from kr6_description.model import default_parameter_file
from kr6_description.pinocchio_model import build_pinocchio_model

THESIS_Q = np.array([0.5, -0.5, math.pi / 6, 0.1, 0.1, 0.1])
#: Thesis chapter 4, figure 4.3: flange pose at THESIS_Q, printed to 4 decimals.
THESIS_X_BF = np.array([
    [0.0123, 0.4827, 0.8757, 0.6299],
    [0.2326, -0.8531, 0.4670, 0.3428],
    [0.9725, 0.1979, -0.1228, 1.2068],
    [0.0, 0.0, 0.0, 1.0],
])
PRINTED_DECIMALS_TOL = 0.5e-4
PINOCCHIO_VS_DH_TOL = 1e-12
SEED = 20261212


def _tree() -> dict:
    return yaml.safe_load(default_parameter_file().read_text())


def test_shipped_model_values_in_si():
    model = default_model()
    assert model.joint_names == tuple(f"joint_a{i}" for i in range(1, 7))
    assert model.theta_offset[1] == -math.pi / 2
    assert model.alpha[0] == -math.pi / 2 and model.alpha[5] == math.pi
    np.testing.assert_array_equal(model.d, [0.675, 0, 0, -0.67, 0, -0.115])
    np.testing.assert_array_equal(model.a, [0.26, 0.68, -0.035, 0, 0, 0])
    np.testing.assert_allclose(np.rad2deg(model.q_max), [185, 35, 154, 350, 130, 350])
    np.testing.assert_allclose(np.rad2deg(model.q_min), [-185, -155, -130, -350, -130, -350])
    np.testing.assert_allclose(np.rad2deg(model.v_max), [156, 156, 156, 343, 362, 659])
    np.testing.assert_allclose(model.a_max, model.v_max / 0.1)
    np.testing.assert_allclose(model.j_max, model.a_max / 0.05)
    np.testing.assert_allclose(model.armature[:3], 300**2 * 8.31e-5)
    assert model.inertia[1][2, 2] == 0.539
    np.testing.assert_array_equal(model.tool("milling_spindle").X_FT[:3, 3], [0.09, 0, 0.375])
    np.testing.assert_array_equal(model.tool().X_FT, np.eye(4))


def test_model_is_immutable():
    model = default_model()
    with pytest.raises(ValueError):
        model.d[0] = 1.0
    with pytest.raises(AttributeError):
        model.name = "other"  # type: ignore[misc]


def test_thesis_fk_matrix_from_dh_chain():
    X_BF = dh_chain(default_model(), THESIS_Q)[5]
    np.testing.assert_allclose(X_BF, THESIS_X_BF, atol=PRINTED_DECIMALS_TOL)


def test_pinocchio_from_urdf_matches_dh_chain():
    model = default_model()
    pin_model = build_pinocchio_model(model)
    data = pin_model.createData()
    flange = pin_model.getFrameId("flange")
    rng = np.random.default_rng(SEED)
    Q = rng.uniform(model.q_min, model.q_max, size=(1000, 6))
    X_dh = dh_chain(model, Q)[:, 5]
    worst = 0.0
    for q, X in zip(Q, X_dh):
        pin.framesForwardKinematics(pin_model, data, q)
        worst = max(worst, float(np.abs(data.oMf[flange].homogeneous - X).max()))
    assert worst <= PINOCCHIO_VS_DH_TOL


def test_effort_limits_cover_full_acceleration():
    """The justification of limits.effort: never torque-limited inside the limits."""
    model = default_model()
    pin_model = build_pinocchio_model(model)
    data = pin_model.createData()
    rng = np.random.default_rng(SEED)
    worst = np.zeros(6)
    for _ in range(5000):
        q = rng.uniform(model.q_min, model.q_max)
        v = model.v_max * rng.uniform(-1, 1, 6)
        a = model.a_max * rng.choice([-1.0, 1.0], 6)
        worst = np.maximum(worst, np.abs(pin.rnea(pin_model, data, q, v, a)))
    assert np.all(worst < model.tau_max), (worst, model.tau_max)


def _write(tmp_path: Path, tree: dict) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_load_model_from_file_equals_default(tmp_path):
    model = load_model(_write(tmp_path, _tree()))
    np.testing.assert_array_equal(model.inertia, default_model().inertia)


@pytest.mark.parametrize("mutate, message", [
    (lambda t: t["dynamics"]["masses"].update(value=[25, 27, 15, 10, 2.5]),
     r"dynamics\.masses\.value: expected shape \(6,\), got \(5,\)"),
    (lambda t: t["dh"]["d"].pop("unit"), r"dh\.d\.unit: missing"),
    (lambda t: t["limits"]["velocity"].update(unit="furlong/s"),
     r"limits\.velocity\.unit: 'furlong/s' is not one of"),
    (lambda t: t["limits"].update(position_max={**t["limits"]["position_max"],
                                                "value": [185, -160, 154, 350, 130, 350]}),
     r"limits\.position_min: joint 2 minimum is not below its maximum"),
    (lambda t: t["dynamics"]["inertia"]["value"][2].__setitem__(0, -1.0),
     r"dynamics\.inertia\.value: link 3 tensor is not positive semi-definite"),
    (lambda t: t["dynamics"]["com"].update(value="heavy"),
     r"dynamics\.com\.value: not numeric"),
    (lambda t: t["tools"].update(default="gripper"),
     r"tools\.default: 'gripper' is not a defined tool"),
    (lambda t: t["tools"]["milling_spindle"]["quaternion_xyzw"].update(value=[0, 0, 0, 2]),
     r"tools\.milling_spindle\.quaternion_xyzw: norm is 2"),
    (lambda t: t.pop("dh"), r"dh: missing"),
    (lambda t: t["joints"].update(names=["joint_a1"] * 6), r"joints\.names: names are not unique"),
    (lambda t: t["drives"]["gear_ratio"]["value"].__setitem__(0, float("nan")),
     r"drives\.gear_ratio\.value: contains NaN"),
])
def test_malformed_files_name_the_field(tmp_path, mutate, message):
    tree = _tree()
    mutate(tree)
    with pytest.raises(ParameterFileError, match=message):
        load_model(_write(tmp_path, tree))


def test_not_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("dh: [unclosed\n")
    with pytest.raises(ParameterFileError, match="is not valid YAML"):
        load_model(bad)
    with pytest.raises(ParameterFileError, match="cannot read"):
        load_model(tmp_path / "nope.yaml")
    with pytest.raises(ParameterFileError, match="format: expected"):
        model_from_dict({"format": "something/9"})
