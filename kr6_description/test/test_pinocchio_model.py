"""The Pinocchio model: parsed once per model and tool, every caller gets its own copy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from kr6_description import default_model
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_description.urdf import generate_urdf, robot_urdf

SEED = 15
TOL = 1e-12


def _fresh_model():
    """A model object no other test has used (the caches key by object)."""
    return dataclasses.replace(default_model())


def test_parsed_once_per_model_and_tool(monkeypatch):
    parse = pin.buildModelFromXML
    calls = []

    def counting(text: str) -> pin.Model:
        calls.append(text)
        return parse(text)

    monkeypatch.setattr(pin, "buildModelFromXML", counting)
    model = _fresh_model()
    for _ in range(3):
        build_pinocchio_model(model, rotor_inertia=True)
        build_pinocchio_model(model, rotor_inertia=False)
    assert len(calls) == 1
    build_pinocchio_model(model, "milling_spindle")
    build_pinocchio_model(model, model.tool("milling_spindle"))
    assert len(calls) == 2
    build_pinocchio_model(_fresh_model())
    assert len(calls) == 3
    assert robot_urdf(model) is robot_urdf(model)


def test_copies_are_independent():
    model = _fresh_model()
    first = build_pinocchio_model(model)
    second = build_pinocchio_model(model, rotor_inertia=False)
    assert first is not second
    first.gravity = pin.Motion(np.array([0.0, 0.0, 9.81]), np.zeros(3))
    third = build_pinocchio_model(model)
    np.testing.assert_array_equal(third.gravity.linear, model.gravity)
    np.testing.assert_array_equal(second.gravity.linear, model.gravity)
    np.testing.assert_array_equal(third.armature, model.armature)
    np.testing.assert_array_equal(second.armature, np.zeros(6))


def test_same_model_as_parsing_the_urdf_afresh():
    model = default_model()
    q = np.random.default_rng(SEED).uniform(model.q_min, model.q_max)
    for tool in ("none", "milling_spindle"):
        cached = build_pinocchio_model(model, tool)
        fresh = pin.buildModelFromXML(generate_urdf(model, tool))
        assert [f.name for f in cached.frames] == [f.name for f in fresh.frames]
        for a, b in zip(cached.inertias, fresh.inertias):
            np.testing.assert_allclose(a.matrix(), b.matrix(), rtol=0, atol=TOL)
        data_cached, data_fresh = cached.createData(), fresh.createData()
        pin.framesForwardKinematics(cached, data_cached, q)
        pin.framesForwardKinematics(fresh, data_fresh, q)
        for a, b in zip(data_cached.oMf, data_fresh.oMf):
            np.testing.assert_allclose(a.homogeneous, b.homogeneous, rtol=0, atol=TOL)
