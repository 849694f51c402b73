"""Types shared by the dynamics formulations, without Pinocchio.

The fast path (:mod:`kr6_dynamics.dynamics`, Pinocchio) and the references it is checked
against (:mod:`kr6_dynamics.rne`, :mod:`kr6_dynamics.lagrange`, written out from the
thesis) take their argument checks, errors, friction law and fixed-step integrator from
here, so a reference never imports the module it checks. Joint vectors are (6,) in the
order joint_a1..joint_a6, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from kr6_description.model import N_JOINTS, RobotModel

INTEGRATION_METHODS = ("rk4", "semi_implicit_euler")


class InvalidDynamicsInputError(ValueError):
    """An argument of a dynamics call is malformed; the message names the argument."""


class SimulationDivergedError(RuntimeError):
    """An integration step produced a non-finite state (step too large for the torques)."""


def shaped_vector(x: object, name: str, size: int = N_JOINTS) -> np.ndarray:
    """``x`` as a float array of shape (size,); finiteness is left to the caller."""
    try:
        array = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InvalidDynamicsInputError(f"{name}: not a numeric vector") from None
    if array.shape != (size,):
        raise InvalidDynamicsInputError(
            f"{name}: expected {size} values, got shape {array.shape}")
    return array


def as_vector(x: object, name: str, size: int = N_JOINTS) -> np.ndarray:
    """``x`` as a finite float array of shape (size,); else InvalidDynamicsInputError."""
    array = shaped_vector(x, name, size)
    if not np.isfinite(array).all():
        raise InvalidDynamicsInputError(f"{name}: contains NaN or infinity")
    return array


@dataclass(frozen=True)
class FrictionModel:
    """Joint friction of the toolbox: ``tau_f = G B v + |G| Fc sign(v)`` (N*m).

    ``B`` (N*m*s/rad) and ``Fc`` (N*m) are the motor-side coefficients of the parameter
    file, ``G`` the gear ratio; ``sign(0) = 0``, so a joint at rest has no friction.
    The torque is what the drive must supply on top of the rigid-body torque.
    """

    viscous: np.ndarray
    coulomb: np.ndarray

    @classmethod
    def from_model(cls, model: RobotModel) -> FrictionModel:
        """Joint-side coefficients ``G B`` and ``|G| Fc`` of ``model``."""
        viscous = model.gear_ratio * model.viscous_friction
        coulomb = np.abs(model.gear_ratio) * model.coulomb_friction
        viscous.setflags(write=False)
        coulomb.setflags(write=False)
        return cls(viscous=viscous, coulomb=coulomb)

    @property
    def is_zero(self) -> bool:
        """True when every coefficient is zero (the shipped parameter file)."""
        return not (self.viscous.any() or self.coulomb.any())

    def torques(self, v: np.ndarray) -> np.ndarray:
        """Friction torques (6,) at joint velocities ``v`` (6,) rad/s."""
        return self.viscous * v + self.coulomb * np.sign(v)


class FixedStepIntegrator:
    """One fixed step of ``q' = v, v' = f(q, v)`` on the state ``x = [q; v]``, in place.

    ``rk4``: classical 4th-order Runge-Kutta. ``semi_implicit_euler`` (symplectic Euler):
    ``v1 = v0 + h f(q0, v0)``, ``q1 = q0 + h v1``. Stage buffers are preallocated; ``f``
    gets read-only use of views of the state and returns a new (size,) array.

    Hot path: :meth:`bind` resolves every view once and returns ``step(h)`` for one state
    array and one ``f``; RK4 stage i lives in one row ``[q_i; v_i; a_i]`` (3 * size,) so
    that its state ``[q_i; v_i]`` and its derivative ``k_i = [v_i; a_i]`` are both
    contiguous views (no copying between stages).
    """

    def __init__(self, method: str = "rk4", size: int = N_JOINTS) -> None:
        if method not in INTEGRATION_METHODS:
            raise InvalidDynamicsInputError(
                f"method: '{method}' is not one of {', '.join(INTEGRATION_METHODS)}")
        self.method = method
        self._n = size
        self._rows = np.empty((4, 3 * size))
        self._tmp = np.empty(size)
        self._bound: tuple[np.ndarray, Callable, Callable[[float], None]] | None = None

    def step(self, x: np.ndarray, f: Callable[[np.ndarray, np.ndarray], np.ndarray],
             h: float) -> None:
        """Advance ``x = [q; v]`` (2 * size,) by ``h`` seconds, in place."""
        bound = self._bound
        if bound is None or bound[0] is not x or bound[1] is not f:
            bound = self._bound = (x, f, self.bind(x, f))
        bound[2](h)

    def bind(self, x: np.ndarray, f: Callable[[np.ndarray, np.ndarray], np.ndarray]
             ) -> Callable[[float], None]:
        """``step(h)``: :meth:`step` of this ``x`` under this ``f``, views resolved once.

        Shares the stage buffers of this instance: use one bound function at a time.
        """
        n = self._n
        xq, xv, tmp = x[:n], x[n:], self._tmp
        add, multiply = np.add, np.multiply
        if self.method == "semi_implicit_euler":
            def semi_implicit_euler(h: float) -> None:
                multiply(f(xq, xv), h, out=tmp)
                add(xv, tmp, out=xv)
                multiply(xv, h, out=tmp)
                add(xq, tmp, out=xq)
            return semi_implicit_euler
        rows = self._rows
        v1, a1 = rows[0, n:2 * n], rows[0, 2 * n:]
        s2, s3, s4 = (row[:2 * n] for row in rows[1:])
        (q2, v2, a2), (q3, v3, a3), (q4, v4, a4) = (
            (row[:n], row[n:2 * n], row[2 * n:]) for row in rows[1:])
        k1, k2, k3, k4 = (row[n:] for row in rows)
        copyto = np.copyto

        def rk4(h: float) -> None:
            copyto(v1, xv)
            copyto(a1, f(xq, xv))
            multiply(k1, 0.5 * h, out=s2)
            add(s2, x, out=s2)
            copyto(a2, f(q2, v2))
            multiply(k2, 0.5 * h, out=s3)
            add(s3, x, out=s3)
            copyto(a3, f(q3, v3))
            multiply(k3, h, out=s4)
            add(s4, x, out=s4)
            copyto(a4, f(q4, v4))
            add(k2, k3, out=k2)
            multiply(k2, 2.0, out=k2)
            add(k2, k1, out=k2)
            add(k2, k4, out=k2)
            multiply(k2, h / 6.0, out=k2)
            add(x, k2, out=x)
        return rk4
