"""KR 6-2 dynamics core (RNE, Euler-Lagrange, Pinocchio), dynamics_server and sim_robot.

The core modules are pure (no rclpy): :mod:`kr6_dynamics.dynamics` (fast path on
Pinocchio), :mod:`kr6_dynamics.rne` and :mod:`kr6_dynamics.lagrange` (the thesis's
formulations, the references) and :mod:`kr6_dynamics.physics` (the simulated arm).
"""

from kr6_dynamics.dynamics import (Dynamics, FixedStepIntegrator, FrictionModel,
                                   InvalidDynamicsInputError, InverseDynamicsResult,
                                   SimulationDivergedError, SimulationResult)
from kr6_dynamics.lagrange import (LagrangeTerms, lagrange_inverse_dynamics,
                                   lagrange_mass_matrix, lagrange_terms)
from kr6_dynamics.physics import END_STOP_MARGIN, EndStopGains, PhysicsStepper, end_stop_gains
from kr6_dynamics.rne import rne_inverse_dynamics

__all__ = [
    "Dynamics", "FixedStepIntegrator", "FrictionModel", "InvalidDynamicsInputError",
    "InverseDynamicsResult", "SimulationResult", "LagrangeTerms",
    "lagrange_inverse_dynamics", "lagrange_mass_matrix", "lagrange_terms",
    "END_STOP_MARGIN", "EndStopGains", "PhysicsStepper", "SimulationDivergedError",
    "end_stop_gains", "rne_inverse_dynamics",
]
