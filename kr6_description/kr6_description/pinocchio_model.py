"""Pinocchio model of the KR 6-2, built from the generated URDF (never typed twice)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kr6_description.model import RobotModel, Tool
from kr6_description.urdf import generate_urdf


def build_pinocchio_model(model: RobotModel, tool: str | Tool | None = None,
                          rotor_inertia: bool = True) -> pin.Model:
    """Pinocchio model from the URDF of ``model``.

    Armature (rotor inertia reflected through the gearbox, G^2 J_rotor) is set when
    ``rotor_inertia``; gravity is the model's physical gravity in base_link.
    """
    pin_model = pin.buildModelFromXML(generate_urdf(model, tool))
    pin_model.armature = model.armature.copy() if rotor_inertia else np.zeros(6)
    pin_model.gravity = pin.Motion(np.asarray(model.gravity, dtype=float), np.zeros(3))
    return pin_model
