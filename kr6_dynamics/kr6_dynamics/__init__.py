"""KR 6-2 dynamics core (RNE, Euler-Lagrange, Pinocchio), dynamics_server and sim_robot.

The core modules are pure (no rclpy): :mod:`kr6_dynamics.dynamics` (fast path on
Pinocchio), :mod:`kr6_dynamics.rne` and :mod:`kr6_dynamics.lagrange` (the thesis's
formulations, the references; they share :mod:`kr6_dynamics.common` with the fast path
and never import Pinocchio) and :mod:`kr6_dynamics.physics` (the simulated arm).
The names below are imported from their modules on first use, so importing a reference
formulation does not load Pinocchio.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "kr6_dynamics.common": ("FixedStepIntegrator", "FrictionModel",
                            "InvalidDynamicsInputError", "SimulationDivergedError"),
    "kr6_dynamics.dynamics": ("Dynamics", "InverseDynamicsResult", "SimulationResult"),
    "kr6_dynamics.lagrange": ("LagrangeTerms", "lagrange_inverse_dynamics",
                              "lagrange_mass_matrix", "lagrange_terms"),
    "kr6_dynamics.physics": ("END_STOP_MARGIN", "EndStopGains", "PhysicsStepper",
                             "end_stop_gains"),
    "kr6_dynamics.rne": ("rne_inverse_dynamics",),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'kr6_dynamics' has no attribute '{name}'")
    return getattr(importlib.import_module(module), name)
