"""Physics of the simulated KR 6-2: fixed steps of the forward dynamics (ABA) with drive
saturation and stiff damped end stops, for the sim_robot node at 1 kHz.

Each step holds the commanded torque, clipped to ``[-tau_max, tau_max]``, and integrates
``M(q) a = tau - C v - g - tau_f(v) + tau_stop(q, v) + J_T^T w_T`` (module
:mod:`kr6_dynamics.dynamics`) with RK4 or semi-implicit Euler.

End stops: beyond a joint limit a one-sided spring-damper acts on that joint alone::

    tau_stop,i = min(0, -K_i (q_i - q_max,i) - D_i v_i)    if q_i > q_max,i
    tau_stop,i = max(0, -K_i (q_i - q_min,i) - D_i v_i)    if q_i < q_min,i

so it never pulls a joint into the stop. :func:`end_stop_gains` sizes the gains by
energy: a joint reaching its stop at ``v_max`` with the saturated drive and gravity
pushing it in (``T_i = tau_max,i + max|g_i|``) comes to rest within
``delta = END_STOP_DESIGN_FRACTION * margin`` even without damping::

    K_i = (I_i v_max,i^2 + 2 T_i delta) / delta^2,    D_i = 2 zeta sqrt(K_i I_i)

with ``I_i`` the largest ``M_ii`` over the workspace (``INERTIA_SAFETY`` added) and
``zeta = END_STOP_DAMPING_RATIO``. For the shipped model with rotor inertia this gives
K = 9.5e6, 1.0e7, 3.0e6, 3.0e6, 3.4e6, 1.1e7 N*m/rad and D = 2.2e4, 2.3e4, 6.8e3,
3.3e3, 3.4e3, 6.1e3 N*m*s/rad (joints 1..6). A step that starts or ends beyond a limit
is redone in ``contact_substeps`` equal substeps, short enough that a joint at ``v_max``
moves at most ``END_STOP_ENTRY_FRACTION * margin`` per substep and that
``omega h, (D / I) h <= CONTACT_STEP_ACCURACY`` (7 substeps at 1 kHz with rotor inertia;
126 without it, the bare wrist being a hundred times lighter). So the overshoot stays
within ``END_STOP_MARGIN`` (0.5 deg) for impacts at up to ``v_max`` with saturation on
(tested at 1 kHz with both integrators: at most about 0.21 deg).

Same inputs give bit-identical states (no randomness, no threads).

The step runs in C (:mod:`kr6_dynamics._physics_kernel`: ABA and RNEA of the chain read
from the Pinocchio model, the integrators and stops as written here) unless the arm has
friction, a tool wrench acts or ``native=False``; then it runs in Python with
Pinocchio's ``aba``, the reference the kernel is tested against
(``kr6_dynamics/test/test_physics_kernel.py``). Why: sim_robot's 1,000 steps per second
were the largest share of the idle stack's CPU; ``bench/bench_dynamics_core.py``
("physics step") prints one step of either in the same run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from kr6_description.model import N_JOINTS, RobotModel, Tool, default_model
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_dynamics._physics_kernel import Chain
from kr6_dynamics.common import (FixedStepIntegrator, FrictionModel, InvalidDynamicsInputError,
                                 SimulationDivergedError, as_vector)

#: The drives limit speed, as a servo drive's speed limiter does: from this multiple of
#: v_max on they cannot accelerate the joint further, and they brake harder the faster it
#: goes, with the full drive torque from SPEED_LIMIT_FULL on. So no command, not even
#: the full drive torque held for seconds, drives a joint into its end stop much faster
#: than v_max (the stops are sized for that impact).
SPEED_LIMIT_START = 1.05
SPEED_LIMIT_FULL = 1.10
#: Guaranteed maximum overshoot beyond a joint limit (rad): 0.5 deg.
END_STOP_MARGIN = math.radians(0.5)
#: Share of the margin the spring alone may use at a full-speed impact.
END_STOP_DESIGN_FRACTION = 0.75
#: Share of the margin a joint at v_max may travel in one contact substep.
END_STOP_ENTRY_FRACTION = 0.2
#: Damping ratio of the stop at the largest joint inertia.
END_STOP_DAMPING_RATIO = 0.5
#: Factor on the sampled inertia and gravity bounds.
INERTIA_SAFETY = 1.05
#: Contact substeps keep omega * h and (D / I) * h at or below this.
CONTACT_STEP_ACCURACY = 0.5
_SAMPLES = 512
_SAMPLE_SEED = 6


@dataclass(frozen=True)
class EndStopGains:
    """End-stop spring-damper per joint and the bounds it was sized from.

    ``stiffness`` K (N*m/rad), ``damping`` D (N*m*s/rad); ``inertia_max`` and
    ``inertia_min`` (kg*m^2) the largest M_ii and smallest 1 / (M^-1)_ii over the
    workspace; ``push`` T (N*m) the largest torque pushing into the stop;
    ``overshoot_bound`` (rad) the undamped energy bound on the overshoot at ``v_max``.
    """

    stiffness: np.ndarray
    damping: np.ndarray
    inertia_max: np.ndarray
    inertia_min: np.ndarray
    push: np.ndarray
    overshoot_bound: np.ndarray


def end_stop_gains(model: RobotModel, rotor_inertia: bool = True,
                   margin: float = END_STOP_MARGIN, gravity: np.ndarray | None = None,
                   tool: str | Tool | None = None) -> EndStopGains:
    """Gains sized by the energy rule of the module docstring (deterministic sampling)."""
    if not (math.isfinite(margin) and margin > 0):
        raise InvalidDynamicsInputError(f"margin: expected a positive angle (rad), got {margin}")
    g = as_vector(model.gravity if gravity is None else gravity, "gravity", 3)
    pin_model = build_pinocchio_model(model, tool, rotor_inertia)
    pin_model.gravity = pin.Motion(g, np.zeros(3))
    data = pin_model.createData()
    rng = np.random.default_rng(_SAMPLE_SEED)
    samples = np.vstack([np.zeros(N_JOINTS), rng.uniform(model.q_min, model.q_max,
                                                         (_SAMPLES, N_JOINTS))])
    inertia_max = np.zeros(N_JOINTS)
    inertia_min = np.full(N_JOINTS, np.inf)
    gravity_max = np.zeros(N_JOINTS)
    for q in samples:
        M = pin.crba(pin_model, data, q)
        inertia_max = np.maximum(inertia_max, np.diag(M))
        inertia_min = np.minimum(inertia_min, 1.0 / np.diag(np.linalg.inv(M)))
        gravity_max = np.maximum(gravity_max,
                                 np.abs(pin.computeGeneralizedGravity(pin_model, data, q)))
    inertia_max *= INERTIA_SAFETY
    inertia_min /= INERTIA_SAFETY
    push = model.tau_max + INERTIA_SAFETY * gravity_max
    delta = END_STOP_DESIGN_FRACTION * margin
    stiffness = (inertia_max * model.v_max**2 + 2.0 * push * delta) / delta**2
    damping = 2.0 * END_STOP_DAMPING_RATIO * np.sqrt(stiffness * inertia_max)
    bound = (push + np.sqrt(push**2 + stiffness * inertia_max * model.v_max**2)) / stiffness
    for array in (stiffness, damping, inertia_max, inertia_min, push, bound):
        array.setflags(write=False)
    return EndStopGains(stiffness=stiffness, damping=damping, inertia_max=inertia_max,
                        inertia_min=inertia_min, push=push, overshoot_bound=bound)


def contact_substeps(gains: EndStopGains, model: RobotModel, dt: float,
                     margin: float = END_STOP_MARGIN) -> int:
    """Substeps per step of ``dt`` s while a joint is beyond a limit (rule above)."""
    h = np.minimum.reduce([
        CONTACT_STEP_ACCURACY * np.sqrt(gains.inertia_min / gains.stiffness),
        CONTACT_STEP_ACCURACY * gains.inertia_min / gains.damping,
        END_STOP_ENTRY_FRACTION * margin / model.v_max,
    ])
    return max(1, math.ceil(dt / float(h.min()) - 1e-9))


class PhysicsStepper:
    """State (q, v) of the simulated arm and its fixed physics step (module docstring).

    ``dt`` (s) and ``method`` ('rk4' or 'semi_implicit_euler') are fixed; ``gravity``
    (base_link, m/s^2, default physical), rotor inertia and friction are chosen once.
    ``saturate`` clips the commanded torque to ``model.tau_max``; ``end_stops`` turns
    the spring-damper stops on; ``native`` lets the C kernel step (module docstring;
    ``native`` tells whether it does). Not thread-safe (one scratch buffer set per
    instance).

    Hot path (sim_robot at 1 kHz): :meth:`step_unchecked` skips the argument checks of
    :meth:`step`; ``state_view`` and ``effort_view`` read the live state without a copy;
    whether the state is beyond a limit is carried from one step to the next, so a free
    step checks the limits once.
    """

    def __init__(self, model: RobotModel | None = None, tool: str | Tool | None = None,
                 dt: float = 1e-3, method: str = "rk4", gravity: np.ndarray | None = None,
                 rotor_inertia: bool = True, friction: bool = True, saturate: bool = True,
                 end_stops: bool = True, margin: float = END_STOP_MARGIN,
                 q0: np.ndarray | None = None, v0: np.ndarray | None = None,
                 native: bool = True) -> None:
        self.model = default_model() if model is None else model
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidDynamicsInputError(f"dt: expected a positive step (s), got {dt}")
        self.dt = float(dt)
        self._integrator = FixedStepIntegrator(method)
        self.method = method
        tool_obj = tool if isinstance(tool, Tool) else self.model.tool(tool)
        g = as_vector(self.model.gravity if gravity is None else gravity, "gravity", 3)
        self._pin = build_pinocchio_model(self.model, tool_obj, rotor_inertia)
        self._pin.gravity = pin.Motion(g, np.zeros(3))
        self._data = self._pin.createData()
        self._frame_id = self._pin.getFrameId(self.model.tool_frame)
        friction_model = FrictionModel.from_model(self.model)
        self._friction = friction_model if friction and not friction_model.is_zero else None
        self._saturate = bool(saturate)
        self._end_stops = bool(end_stops)
        self.margin = float(margin)
        self.gains = end_stop_gains(self.model, rotor_inertia, margin, g, tool_obj)
        self.contact_substeps = contact_substeps(self.gains, self.model, self.dt, margin)
        self._q_min = self.model.q_min.tolist()
        self._q_max = self.model.q_max.tolist()
        self._k = self.gains.stiffness.tolist()
        self._d = self.gains.damping.tolist()
        self._tau_max = np.array(self.model.tau_max)
        self._tau_min = -self._tau_max
        self._inv_v_max = 1.0 / np.array(self.model.v_max)
        self._speed = np.empty(N_JOINTS)
        self._x = np.zeros(2 * N_JOINTS)
        self._xq = self._x[:N_JOINTS]
        self._x_saved = np.empty(2 * N_JOINTS)
        self._drive = np.zeros(N_JOINTS)
        self._tau = np.empty(N_JOINTS)
        self._zero = np.zeros(2 * N_JOINTS)
        self._state_view = self._x.view()
        self._state_view.flags.writeable = False
        self._effort_view = self._drive.view()
        self._effort_view.flags.writeable = False
        self._wrench: np.ndarray | None = None
        self._beyond = False
        self._steps = 0
        self._t0 = 0.0
        integrator = self._integrator
        self._step_driven = integrator.bind(self._x, self._make_driven_accelerations())
        self._step_free = integrator.bind(self._x, self._free_accelerations)
        self._step_contact = integrator.bind(self._x, self._contact_accelerations)
        self._kernel = (Chain(np.array(self._kernel_constants()), self._x, self._drive)
                        if native and self._friction is None else None)
        self.reset(np.zeros(N_JOINTS) if q0 is None else q0,
                   np.zeros(N_JOINTS) if v0 is None else v0)

    def _kernel_constants(self) -> list[float]:
        """The constants of :class:`kr6_dynamics._physics_kernel.Chain`, in its order:
        per joint the placement (R row-major, p), mass, centre of mass, rotational
        inertia about it and armature, read from the Pinocchio model; then gravity and
        the limits, drive and end-stop constants of this stepper."""
        pm = self._pin
        if [j.shortname() for j in pm.joints[1:]] != ["JointModelRZ"] * N_JOINTS or \
                list(pm.parents[1:]) != list(range(N_JOINTS)):
            raise InvalidDynamicsInputError("native physics: expected a serial chain of "
                                            "six revolute joints about their z axes")
        values: list[float] = []
        for i in range(1, N_JOINTS + 1):
            placement, inertia = pm.jointPlacements[i], pm.inertias[i]
            values += placement.rotation.ravel().tolist() + placement.translation.tolist()
            values += [inertia.mass, *inertia.lever.tolist(), *inertia.inertia.ravel().tolist()]
            values.append(float(pm.armature[i - 1]))
        values += pm.gravity.linear.tolist()
        for array in (self.model.q_min, self.model.q_max, self._tau_max, self._inv_v_max,
                      self.gains.stiffness, self.gains.damping):
            values += np.asarray(array, dtype=float).tolist()
        values += [SPEED_LIMIT_START, SPEED_LIMIT_FULL, float(self.contact_substeps),
                   float(self.method == "rk4"), float(self._saturate), float(self._end_stops)]
        return values

    @property
    def native(self) -> bool:
        """True when steps without a tool wrench run in the C kernel."""
        return self._kernel is not None

    @property
    def saturate(self) -> bool:
        """Whether the commanded torque is clipped to ``model.tau_max`` (fixed)."""
        return self._saturate

    @property
    def end_stops(self) -> bool:
        """Whether the spring-damper end stops act (fixed)."""
        return self._end_stops

    @property
    def t(self) -> float:
        """Simulated time (s): start time plus steps taken times dt."""
        return self._t0 + self._steps * self.dt

    @property
    def q(self) -> np.ndarray:
        """Joint positions (6,) rad (a copy)."""
        return self._x[:N_JOINTS].copy()

    @property
    def v(self) -> np.ndarray:
        """Joint velocities (6,) rad/s (a copy)."""
        return self._x[N_JOINTS:].copy()

    @property
    def effort(self) -> np.ndarray:
        """Drive torque (6,) N*m applied in the last step, after saturation (a copy)."""
        return self._drive.copy()

    @property
    def state_view(self) -> np.ndarray:
        """Read-only view (12,) of the live state [q; v] (rad, rad/s), no copy.

        It changes with every step and reset; copy what must be kept.
        """
        return self._state_view

    @property
    def effort_view(self) -> np.ndarray:
        """Read-only view (6,) of the live drive torque (N*m, see ``effort``), no copy."""
        return self._effort_view

    def reset(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        """Set the state; with end stops, q must lie within the limits plus the margin."""
        q = as_vector(q, "q")
        v = np.zeros(N_JOINTS) if v is None else as_vector(v, "v")
        if not math.isfinite(t):
            raise InvalidDynamicsInputError(f"t: expected a finite time (s), got {t}")
        if self.end_stops:
            outside = np.flatnonzero((q < self.model.q_min - self.margin)
                                     | (q > self.model.q_max + self.margin))
            if outside.size:
                raise InvalidDynamicsInputError(
                    f"q: joint {outside[0] + 1} is beyond its limit by more than the "
                    f"end-stop margin")
        self._x[:N_JOINTS] = q
        self._x[N_JOINTS:] = v
        self._beyond = self._beyond_limits(self._xq)
        if self._kernel is not None:
            self._kernel.set_beyond(self._beyond)
        self._drive[:] = 0.0
        self._steps = 0
        self._t0 = float(t)

    def end_stop_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """End-stop torques (6,) N*m at state (q, v) (zero inside the limits)."""
        tau = np.zeros(N_JOINTS)
        self._add_stop_torques(as_vector(q, "q"), as_vector(v, "v"), tau)
        return tau

    def _beyond_limits(self, q: np.ndarray) -> bool:
        for q_i, low, high in zip(q.tolist(), self._q_min, self._q_max):
            if q_i > high or q_i < low:
                return True
        return False

    def _add_stop_torques(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        for i, (q_i, v_i) in enumerate(zip(q.tolist(), v.tolist())):
            if q_i > self._q_max[i]:
                tau[i] += min(-self._k[i] * (q_i - self._q_max[i]) - self._d[i] * v_i, 0.0)
            elif q_i < self._q_min[i]:
                tau[i] += max(-self._k[i] * (q_i - self._q_min[i]) - self._d[i] * v_i, 0.0)

    def _drive_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        tau = self._tau
        np.copyto(tau, self._drive)
        if self._friction is not None:
            tau -= self._friction.torques(v)
        if self._wrench is not None:
            J = pin.computeFrameJacobian(self._pin, self._data, q, self._frame_id,
                                         pin.LOCAL_WORLD_ALIGNED)
            tau += J.T @ self._wrench
        return tau

    def _free_accelerations(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return pin.aba(self._pin, self._data, q, v, self._drive_torques(q, v))

    def _make_driven_accelerations(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """``f(q, v)``: ABA under the drive torque alone (no friction, no wrench), lean."""
        aba, model, data, drive = pin.aba, self._pin, self._data, self._drive

        def driven_accelerations(q: np.ndarray, v: np.ndarray) -> np.ndarray:
            return aba(model, data, q, v, drive)

        return driven_accelerations

    def _contact_accelerations(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        tau = self._drive_torques(q, v)
        self._add_stop_torques(q, v, tau)
        return pin.aba(self._pin, self._data, q, v, tau)

    def step(self, tau: np.ndarray, tool_wrench: np.ndarray | None = None) -> None:
        """Advance one step of ``dt`` holding the drive torque ``tau`` (6,) N*m.

        ``tool_wrench`` [f; n] (N, N*m) is exerted by the environment at the tool0
        origin, base_link axes, over this step. A step that starts or ends beyond a
        joint limit is (re)done in ``contact_substeps`` substeps with the stop torques.
        Raises SimulationDivergedError (state unchanged) if the state does not stay
        finite.
        """
        tau = as_vector(tau, "tau")
        wrench = None if tool_wrench is None else as_vector(tool_wrench, "tool_wrench")
        self.step_unchecked(tau, wrench)

    def step_unchecked(self, tau: np.ndarray, tool_wrench: np.ndarray | None = None) -> None:
        """:meth:`step` for arguments the caller vouches for (the controller's hot path).

        ``tau`` (and ``tool_wrench`` unless None) must be float64 arrays of shape (6,);
        that is not checked. A NaN or infinity in them ends as SimulationDivergedError
        with the state unchanged, as any divergence does.
        """
        if self._kernel is not None and tool_wrench is None:
            self._wrench = None
            result = self._kernel.step(tau, self.dt)
            if result < 0:
                self._diverged()
            self._beyond = bool(result)
            self._steps += 1
            return
        drive = self._drive
        if self._saturate:
            np.minimum(tau, self._tau_max, out=drive)
            np.maximum(drive, self._tau_min, out=drive)
            speed = self._speed
            np.abs(self._x[N_JOINTS:], out=speed)
            speed *= self._inv_v_max
            if speed.max() > SPEED_LIMIT_START:
                self._limit_speed(drive, speed)
        else:
            np.copyto(drive, tau)
        self._wrench = tool_wrench
        free_step = (self._step_driven if tool_wrench is None and self._friction is None
                     else self._step_free)
        x, saved = self._x, self._x_saved
        np.copyto(saved, x)
        if not self._end_stops:
            free_step(self.dt)
            beyond = self._beyond_limits(self._xq)
        elif self._beyond:
            beyond = self._substeps()
        else:
            free_step(self.dt)
            beyond = self._beyond_limits(self._xq)
            if beyond:
                np.copyto(x, saved)
                beyond = self._substeps()
        if x.dot(self._zero) != 0.0:
            np.copyto(x, saved)
            self._diverged()
        self._beyond = beyond
        if self._kernel is not None:
            self._kernel.set_beyond(beyond)
        self._steps += 1

    def _diverged(self) -> None:
        raise SimulationDivergedError(
            f"step at t = {self.t:.6f} s: state not finite (torque or wrench too large "
            f"for dt = {self.dt} s?)")

    def servo_steps(self, count: int, ref_qv: np.ndarray, ref_a: np.ndarray | None,
                    tau_ff: np.ndarray | None, gains: np.ndarray) -> None:
        """``count`` steps under computed-torque control toward a constant reference::

            tau = ID(q, v, a_ref + kp (q_ref - q) + kd (v_ref - v)) + tau_ff

        with ID this stepper's own inverse dynamics (its model, gravity and rotor
        inertia; plus the friction it simulates, compensated), N*m. ``ref_qv`` (12,)
        [q_ref; v_ref] (rad, rad/s), ``ref_a`` (6,) rad/s^2 and ``tau_ff`` (6,) N*m (None:
        zero), ``gains`` (12,) [kp; kd] per joint (1/s^2, 1/s), all float64 arrays the
        caller vouches for (as :meth:`step_unchecked`). Raises SimulationDivergedError
        at the first step that diverges (the steps before it are kept).
        """
        if self._kernel is not None:
            done, result = self._kernel.servo_steps(count, ref_qv, ref_a, tau_ff, gains,
                                                    self.dt)
            self._steps += done
            if result < 0:
                self._diverged()
            self._beyond = bool(result) if done else self._beyond
            return
        errors = np.empty(2 * N_JOINTS)
        for _ in range(count):
            np.subtract(ref_qv, self._x, out=errors)
            errors *= gains
            a_cmd = errors[:N_JOINTS] if ref_a is None else errors[:N_JOINTS] + ref_a
            a_cmd = a_cmd + errors[N_JOINTS:]
            tau = pin.rnea(self._pin, self._data, self._xq, self._x[N_JOINTS:], a_cmd)
            if self._friction is not None:
                tau += self._friction.torques(self._x[N_JOINTS:])
            if tau_ff is not None:
                tau += tau_ff
            self.step_unchecked(tau)

    def step_time(self, offset: int = 0) -> float:
        """Simulated time (s) ``offset`` steps from now (:attr:`t` at that step)."""
        return self._t0 + (self._steps + offset) * self.dt

    def track_steps(self, count: int, start: float, times: np.ndarray, k: int,
                    seg_t0: float, matrix: np.ndarray, chunk_first: int,
                    chunk_t0: np.ndarray, chunk: np.ndarray, packed: np.ndarray,
                    limits: np.ndarray, tol: np.ndarray | None, t_stop: float,
                    gains: np.ndarray) -> tuple[int, int, int]:
        """Steps of the joint_trajectory_controller's loop in the C kernel
        (:meth:`kr6_dynamics.joint_trajectory.TrajectorySampler.native_steps` says which):
        (steps run, segment, references clamped); (0, k, 0) without the kernel."""
        if self._kernel is None:
            return 0, k, 0
        done, k, clamped, result = self._kernel.track_steps(
            count, self._t0, self._steps, self.dt, start, times, k, seg_t0, matrix,
            chunk_first, chunk_t0, chunk, packed, limits, tol, t_stop, gains)
        if done:
            self._steps += done
            self._beyond = bool(result)
        return done, k, clamped

    def _limit_speed(self, drive: np.ndarray, speed: np.ndarray) -> None:
        """The drives' speed limiter (:data:`SPEED_LIMIT_START`): overspeeding joints get
        at most a braking torque, the full drive torque at :data:`SPEED_LIMIT_FULL`."""
        v = self._x[N_JOINTS:]
        for i in np.flatnonzero(speed > SPEED_LIMIT_START).tolist():
            share = min(1.0, (speed[i] - SPEED_LIMIT_START) / (SPEED_LIMIT_FULL
                                                                - SPEED_LIMIT_START))
            brake = share * self._tau_max[i]
            drive[i] = min(drive[i], -brake) if v[i] > 0 else max(drive[i], brake)

    def _substeps(self) -> bool:
        """The step in ``contact_substeps`` substeps; True if it ends beyond a limit."""
        h = self.dt / self.contact_substeps
        for _ in range(self.contact_substeps):
            self._step_contact(h)
        return self._beyond_limits(self._xq)
