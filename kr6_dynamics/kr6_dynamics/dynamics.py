"""Fast equations of motion of the KR 6-2 on Pinocchio, and fixed-step simulation.

Joint space, SI units, joint vectors ``q, v, a, tau`` (rad, rad/s, rad/s^2, N*m) in the
order joint_a1..joint_a6. The equations of motion (thesis eq. 2.4 / 3.50, with drive
terms added) are::

    tau = M(q) a + C(q, v) v + g(q) + tau_f(v) - J_T(q)^T w_T

``M`` includes the reflected rotor inertia (armature, G^2 J_rotor) when asked; ``g``
uses a gravity vector in base_link (physical default [0, 0, -9.81] m/s^2; the thesis's
ARTE calls pass [0, 0, +9.81] and print torques of the opposite sign); ``tau_f`` is the
toolbox friction law of :class:`FrictionModel`; ``w_T = [f; n]`` is the wrench the
environment exerts on the tool at the tool0 origin, expressed in base_link axes, and
``J_T`` the LOCAL_WORLD_ALIGNED Jacobian of tool0 (linear rows first).

:mod:`kr6_dynamics.rne` and :mod:`kr6_dynamics.lagrange` compute the same torques from
the thesis's formulations; this module is the fast path the nodes use. The types they
share (friction law, argument checks, errors, integrator) live in
:mod:`kr6_dynamics.common`, which does not import Pinocchio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Union

import numpy as np
import pinocchio as pin

from kr6_description.model import N_JOINTS, RobotModel, Tool, default_model
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_dynamics.common import (INTEGRATION_METHODS, FixedStepIntegrator, FrictionModel,
                                 InvalidDynamicsInputError, SimulationDivergedError,
                                 as_vector, shaped_vector)

__all__ = ["INTEGRATION_METHODS", "Dynamics", "FixedStepIntegrator", "FrictionModel",
           "InvalidDynamicsInputError", "InverseDynamicsResult", "SimulationDivergedError",
           "SimulationResult", "TorqueInput", "as_vector"]

#: Torque input of :meth:`Dynamics.simulate`: a constant vector or ``(t, q, v) -> tau``.
TorqueInput = Union[np.ndarray, Callable[[float, np.ndarray, np.ndarray], np.ndarray]]

def _name_non_finite(**arrays: np.ndarray | None) -> None:
    """Raise naming the first argument that holds a NaN or infinity (if any does)."""
    for name, array in arrays.items():
        if array is not None and not np.isfinite(array).all():
            raise InvalidDynamicsInputError(f"{name}: contains NaN or infinity")


@dataclass(frozen=True)
class InverseDynamicsResult:
    """Inverse dynamics split into its terms (N*m); ``tau`` is their sum.

    ``tau = inertial + coriolis + gravity + friction + tool`` with ``inertial = M a``,
    ``coriolis = C(q, v) v``, ``gravity = g(q)``, ``friction = tau_f(v)`` and
    ``tool = -J_T^T w_T``; ``mass_matrix`` is ``M(q)`` (kg*m^2), armature included when
    rotor inertia was selected. Terms that were switched off are zero.
    """

    tau: np.ndarray
    inertial: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    friction: np.ndarray
    tool: np.ndarray
    mass_matrix: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of :meth:`Dynamics.simulate`.

    ``t`` (N+1,) s, ``q`` and ``v`` (N+1, 6) the state at each ``t``; ``tau`` (N, 6) the
    joint torque held over step k, i.e. on ``[t[k], t[k+1])`` (N*m).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray


class _Variant:
    """One Pinocchio model (with or without armature), its scratch data and gravity."""

    __slots__ = ("model", "data", "gravity", "is_default_gravity", "default_gravity")

    def __init__(self, model: pin.Model, default_gravity: np.ndarray) -> None:
        self.model = model
        self.data = model.createData()
        self.default_gravity = default_gravity
        self.gravity = tuple(default_gravity)
        self.is_default_gravity = True
        model.gravity = pin.Motion(default_gravity, np.zeros(3))

    def use_gravity(self, gravity: object) -> None:
        """Set the model's gravity (base_link, m/s^2) only when it changes."""
        if gravity is None:
            if not self.is_default_gravity:
                self.model.gravity = pin.Motion(self.default_gravity, np.zeros(3))
                self.gravity = tuple(self.default_gravity)
                self.is_default_gravity = True
            return
        try:
            array = np.asarray(gravity, dtype=float)
        except (TypeError, ValueError):
            raise InvalidDynamicsInputError("gravity: not a numeric vector") from None
        if array.shape != (3,):
            raise InvalidDynamicsInputError(
                f"gravity: expected 3 values (m/s^2), got shape {array.shape}")
        wanted = (float(array[0]), float(array[1]), float(array[2]))
        if wanted == self.gravity:
            return
        if not all(map(math.isfinite, wanted)):
            raise InvalidDynamicsInputError("gravity: contains NaN or infinity")
        self.model.gravity = pin.Motion(np.array(wanted), np.zeros(3))
        self.gravity = wanted
        self.is_default_gravity = wanted == tuple(self.default_gravity)


class Dynamics:
    """Equations of motion of the KR 6-2 (module docstring) on Pinocchio.

    Holds two Pinocchio models of ``model`` with tool ``tool`` (one with armature, one
    without) and their scratch data, so an instance is not thread-safe: give each
    thread its own. Every method validates its arguments and raises
    :class:`InvalidDynamicsInputError` naming the bad one; ``gravity=None`` means the
    model's physical gravity (base_link, m/s^2).
    """

    def __init__(self, model: RobotModel | None = None, tool: str | Tool | None = None) -> None:
        self.model = default_model() if model is None else model
        self.tool = tool if isinstance(tool, Tool) else self.model.tool(tool)
        gravity = np.array(self.model.gravity, dtype=float)
        self._rotor = _Variant(build_pinocchio_model(self.model, self.tool, True), gravity)
        self._rigid = _Variant(build_pinocchio_model(self.model, self.tool, False), gravity)
        self.tool_frame_id = self._rotor.model.getFrameId(self.model.tool_frame)
        self.friction = FrictionModel.from_model(self.model)
        self._friction_on = not self.friction.is_zero
        self._viscous = self.friction.viscous if self.friction.viscous.any() else None
        self._coulomb = self.friction.coulomb if self.friction.coulomb.any() else None
        self._zero = np.zeros(N_JOINTS)

    def pinocchio_model(self, rotor_inertia: bool = True) -> pin.Model:
        """The Pinocchio model used (armature set when ``rotor_inertia``)."""
        return (self._rotor if rotor_inertia else self._rigid).model

    def _variant(self, rotor_inertia: bool, gravity: object) -> _Variant:
        variant = self._rotor if rotor_inertia else self._rigid
        if gravity is not None or not variant.is_default_gravity:
            variant.use_gravity(gravity)
        return variant

    def _add_friction(self, tau: np.ndarray, v: np.ndarray) -> None:
        """``tau += tau_f(v)`` in place, skipping terms whose coefficients are all zero."""
        if self._viscous is not None:
            tau += self._viscous * v
        if self._coulomb is not None:
            tau += self._coulomb * np.sign(v)

    def _wrench_torques(self, variant: _Variant, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``J_T(q)^T w`` for a wrench w = [f; n] at tool0 in base_link axes."""
        J = pin.computeFrameJacobian(variant.model, variant.data, q, self.tool_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        return J.T @ w

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6, 6) of tool0: rows [linear; angular] in base_link axes."""
        q = as_vector(q, "q")
        return pin.computeFrameJacobian(self._rotor.model, self._rotor.data, q,
                                        self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)

    def friction_torques(self, v: np.ndarray) -> np.ndarray:
        """Friction torques ``G B v + |G| Fc sign(v)`` (N*m) at joint velocities v."""
        return self.friction.torques(as_vector(v, "v"))

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         gravity: object = None, rotor_inertia: bool = True,
                         friction: bool = True,
                         tool_wrench: np.ndarray | None = None) -> np.ndarray:
        """Joint torques (6,) N*m producing accelerations ``a`` at state (q, v).

        ``tau = M a + C v + g + tau_f - J_T^T w_T`` (RNEA; module docstring). A NaN or
        infinity in an input shows in the result, which is checked once.
        """
        q = shaped_vector(q, "q")
        v = shaped_vector(v, "v")
        a = shaped_vector(a, "a")
        variant = self._variant(rotor_inertia, gravity)
        tau = pin.rnea(variant.model, variant.data, q, v, a)
        if friction and self._friction_on:
            self._add_friction(tau, v)
        if tool_wrench is not None:
            w = as_vector(tool_wrench, "tool_wrench")
            tau -= self._wrench_torques(variant, q, w)
        if tau @ self._zero != 0.0:
            _name_non_finite(q=q, v=v, a=a)
        return tau

    def inverse_dynamics_terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                               gravity: object = None, rotor_inertia: bool = True,
                               friction: bool = True,
                               tool_wrench: np.ndarray | None = None) -> InverseDynamicsResult:
        """Inverse dynamics with every term of the equation of motion, for the service."""
        q = as_vector(q, "q")
        v = as_vector(v, "v")
        a = as_vector(a, "a")
        w = None if tool_wrench is None else as_vector(tool_wrench, "tool_wrench")
        variant = self._variant(rotor_inertia, gravity)
        model, data = variant.model, variant.data
        M = pin.crba(model, data, q).copy()
        inertial = M @ a
        gravity_tau = pin.computeGeneralizedGravity(model, data, q).copy()
        coriolis = pin.nonLinearEffects(model, data, q, v) - gravity_tau
        friction_tau = self.friction.torques(v) if friction else np.zeros(N_JOINTS)
        tool_tau = -self._wrench_torques(variant, q, w) if w is not None else np.zeros(N_JOINTS)
        tau = pin.rnea(model, data, q, v, a) + friction_tau + tool_tau
        for array in (tau, inertial, coriolis, gravity_tau, friction_tau, tool_tau, M):
            array.setflags(write=False)
        return InverseDynamicsResult(tau=tau, inertial=inertial, coriolis=coriolis,
                                     gravity=gravity_tau, friction=friction_tau,
                                     tool=tool_tau, mass_matrix=M)

    def mass_matrix(self, q: np.ndarray, rotor_inertia: bool = True) -> np.ndarray:
        """Joint-space mass matrix M(q) (6, 6) kg*m^2 (CRBA), symmetric positive definite."""
        q = as_vector(q, "q")
        variant = self._rotor if rotor_inertia else self._rigid
        return pin.crba(variant.model, variant.data, q).copy()

    def gravity_torques(self, q: np.ndarray, gravity: object = None) -> np.ndarray:
        """Generalised gravity g(q) (6,) N*m: the torque holding the arm still."""
        q = as_vector(q, "q")
        variant = self._variant(True, gravity)
        return pin.computeGeneralizedGravity(variant.model, variant.data, q).copy()

    def coriolis_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis and centrifugal torques C(q, v) v (6,) N*m (thesis h, eq. 3.53)."""
        q = as_vector(q, "q")
        v = as_vector(v, "v")
        model, data = self._rigid.model, self._rigid.data
        return pin.rnea(model, data, q, v, self._zero) - pin.computeGeneralizedGravity(
            model, data, q)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray, rotor_inertia: bool = True) -> float:
        """Kinetic energy 1/2 v^T M(q) v (J), rotors included when ``rotor_inertia``."""
        M = self.mass_matrix(q, rotor_inertia)
        v = as_vector(v, "v")
        return 0.5 * float(v @ M @ v)

    def potential_energy(self, q: np.ndarray, gravity: object = None) -> float:
        """Potential energy -sum m_i gravity . p_Ci (J), zero with the centres at the base."""
        q = as_vector(q, "q")
        variant = self._variant(True, gravity)
        return float(pin.computePotentialEnergy(variant.model, variant.data, q))

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                         gravity: object = None, rotor_inertia: bool = True,
                         friction: bool = True,
                         tool_wrench: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations (6,) rad/s^2 under drive torques ``tau`` (ABA).

        Solves the module's equation of motion for ``a``:
        ``M a = tau - C v - g - tau_f + J_T^T w_T``.
        """
        q = shaped_vector(q, "q")
        v = shaped_vector(v, "v")
        tau = shaped_vector(tau, "tau")
        variant = self._variant(rotor_inertia, gravity)
        if friction and self._friction_on:
            tau = tau - self.friction.torques(v)
        if tool_wrench is not None:
            tau = tau + self._wrench_torques(variant, q, as_vector(tool_wrench, "tool_wrench"))
        a = pin.aba(variant.model, variant.data, q, v, tau)
        if a @ self._zero != 0.0:
            _name_non_finite(q=q, v=v, tau=tau)
        return a

    def acceleration_function(self, gravity: object = None, rotor_inertia: bool = True,
                              friction: bool = True, tool_wrench: np.ndarray | None = None
                              ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """``f(q, v, tau) -> a`` (forward dynamics without argument checks) for integrators.

        ``f`` owns a copy of the Pinocchio model and its scratch data, so calls of this
        instance (say, a torque callback computing gravity_torques) cannot disturb it.
        """
        model = self._variant(rotor_inertia, gravity).model.copy()
        data = model.createData()
        w = None if tool_wrench is None else as_vector(tool_wrench, "tool_wrench")
        friction_model = self.friction if friction and self._friction_on else None
        frame_id = self.tool_frame_id

        def f(q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if friction_model is not None:
                tau = tau - friction_model.torques(v)
            if w is not None:
                J = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL_WORLD_ALIGNED)
                tau = tau + J.T @ w
            return pin.aba(model, data, q, v, tau)

        return f

    def torque_function(self, gravity: object = None, rotor_inertia: bool = True,
                        friction: bool = True
                        ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """``f(q, v, a) -> tau`` (inverse dynamics without argument checks) for controllers.

        The same torques as :meth:`inverse_dynamics` without a tool wrench, for float64
        (6,) arrays the caller vouches for (a NaN or infinity just shows in ``tau``); the
        result is a new array. Like :meth:`acceleration_function`, ``f`` owns a copy of
        the Pinocchio model and its scratch data.
        """
        model = self._variant(rotor_inertia, gravity).model.copy()
        data = model.createData()
        rnea = pin.rnea
        if not (friction and self._friction_on):
            def f(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
                return rnea(model, data, q, v, a)
            return f
        add_friction = self._add_friction

        def f_friction(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
            tau = rnea(model, data, q, v, a)
            add_friction(tau, v)
            return tau

        return f_friction

    def simulate(self, q0: np.ndarray, v0: np.ndarray, torque: TorqueInput, duration: float,
                 dt: float = 1e-3, method: str = "rk4", gravity: object = None,
                 rotor_inertia: bool = True, friction: bool = True,
                 tool_wrench: np.ndarray | None = None) -> SimulationResult:
        """Integrate the equations of motion with a fixed step ``dt`` for ``duration`` s.

        ``torque`` is a constant (6,) vector or a callable ``(t, q, v) -> tau``, sampled at
        the start of each step and held over it (as a digital controller does). No torque
        saturation and no joint limits: see :class:`kr6_dynamics.physics.PhysicsStepper`.
        """
        x = np.concatenate([as_vector(q0, "q0"), as_vector(v0, "v0")])
        q, v = x[:N_JOINTS], x[N_JOINTS:]
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidDynamicsInputError(f"dt: expected a positive step (s), got {dt}")
        if not (math.isfinite(duration) and duration > 0):
            raise InvalidDynamicsInputError(
                f"duration: expected a positive time (s), got {duration}")
        steps = max(1, math.ceil(duration / dt - 1e-9))
        integrator = FixedStepIntegrator(method)
        constant = None if callable(torque) else as_vector(torque, "torque")
        f = self.acceleration_function(gravity, rotor_inertia, friction, tool_wrench)
        t = np.arange(steps + 1) * dt
        qs = np.empty((steps + 1, N_JOINTS))
        vs = np.empty((steps + 1, N_JOINTS))
        taus = np.empty((steps, N_JOINTS))
        qs[0], vs[0] = q, v
        held = np.empty(N_JOINTS)

        def accelerations(q_s: np.ndarray, v_s: np.ndarray) -> np.ndarray:
            return f(q_s, v_s, held)

        for k in range(steps):
            if constant is None:
                held[:] = as_vector(torque(float(t[k]), q.copy(), v.copy()), "torque(t, q, v)")
            else:
                held[:] = constant
            taus[k] = held
            integrator.step(x, accelerations, dt)
            qs[k + 1], vs[k + 1] = q, v
        if not np.isfinite(x).all():
            raise SimulationDivergedError(
                f"simulate: state not finite at t = {t[-1]:.6f} s; use a smaller dt")
        return SimulationResult(t=t, q=qs, v=vs, tau=taus)
