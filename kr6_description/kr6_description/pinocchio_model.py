"""Pinocchio model of the KR 6-2, built from the generated URDF (never typed twice).

The URDF is generated and parsed once per process for each robot model and tool
(:class:`~kr6_description.model.PerModelCache`); every caller gets its own copy of that
model, so setting its gravity or armature never reaches another.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kr6_description.model import PerModelCache, RobotModel, Tool
from kr6_description.urdf import robot_urdf

_PARSED: PerModelCache[pin.Model] = PerModelCache(
    lambda model, tool: pin.buildModelFromXML(robot_urdf(model, tool)))


def build_pinocchio_model(model: RobotModel, tool: str | Tool | None = None,
                          rotor_inertia: bool = True) -> pin.Model:
    """A new Pinocchio model of ``model`` with ``tool`` (a copy of the one parsed model).

    Armature (rotor inertia reflected through the gearbox, G^2 J_rotor) is set when
    ``rotor_inertia``; gravity is the model's physical gravity in base_link.
    """
    pin_model = _PARSED.get(model, tool).copy()
    pin_model.armature = model.armature.copy() if rotor_inertia else np.zeros(6)
    pin_model.gravity = pin.Motion(np.asarray(model.gravity, dtype=float), np.zeros(3))
    return pin_model
