"""Benchmark of the dynamics core (no ROS): per-call times and simulation rates.

Run in the workspace environment, e.g. ``./kr6 exec -- python bench/bench_dynamics_core.py``
(or with ``PYTHONPATH=kr6_description:kr6_dynamics``). Times are the best of
``REPEATS`` timeit runs, in microseconds per call.
"""

from __future__ import annotations

import time
import timeit
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from kr6_description import default_model
from kr6_dynamics.dynamics import Dynamics
from kr6_dynamics.lagrange import lagrange_inverse_dynamics
from kr6_dynamics.physics import PhysicsStepper
from kr6_dynamics.rne import rne_inverse_dynamics
from kr6_dynamics.servo import ServoGains

FAST_PATH_TARGET_US = 5.0
#: The C physics step (PhysicsStepper native) must be at least this much faster than the
#: Python one (native=False) measured in the same run, for a servo step of sim_robot.
NATIVE_SPEEDUP_TARGET = 3.0
REPEATS = 5
SEED = 7
SIMULATED_STEPS = 2000
#: Simulated seconds of the trajectory-following measurement.
TRAJECTORY_S = 4.0


@dataclass(frozen=True)
class CoreBenchmark:
    """Per-call times (us) and simulation rates (steps/s) of the dynamics core."""

    rne_us: float
    lagrange_us: float
    inverse_dynamics_us: float
    pin_rnea_us: float
    forward_dynamics_us: float
    pin_aba_us: float
    simulate_rk4_steps_per_s: float
    simulate_semi_implicit_steps_per_s: float
    stepper_rk4_steps_per_s: float
    stepper_semi_implicit_steps_per_s: float
    stepper_contact_rk4_steps_per_s: float
    #: One servo step (computed torque + physics, as sim_robot runs), C and Python (us),
    #: by integrator; and the C hold step in batches of 4 (one publish period).
    servo_step_us: dict[str, tuple[float, float]]
    hold_batch_us: float
    #: A step of the joint_trajectory_controller following a streamed trajectory (a
    #: point every 4 ms) plus its servo step, as sim_robot runs it in batches of 4:
    #: (C kernel where it can, Python reference_at throughout) (us).
    trajectory_step_us: tuple[float, float]

    @property
    def fast_path_passed(self) -> bool:
        """True when inverse_dynamics meets FAST_PATH_TARGET_US."""
        return self.inverse_dynamics_us <= FAST_PATH_TARGET_US


def _per_call_us(call: Callable[[], object], number: int) -> float:
    return min(timeit.repeat(call, number=number, repeat=REPEATS)) / number * 1e6


def _steps_per_s(run: Callable[[], object], steps: int) -> float:
    best = min(_wall(run) for _ in range(3))
    return steps / best


def _wall(run: Callable[[], object]) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def _stepper_run(stepper: PhysicsStepper, q0: np.ndarray, tau: Callable[[np.ndarray],
                                                                        np.ndarray]) -> None:
    stepper.reset(q0)
    for _ in range(SIMULATED_STEPS):
        stepper.step(tau(stepper.q))


def _trajectory_step_us(model, q: np.ndarray, gains: np.ndarray, native: bool) -> float:
    """Per step (us): TRAJECTORY_S of a streamed wave, 4 steps per wake-up as sim_robot."""
    from kr6_dynamics.joint_trajectory import TrajectoryController, TrajectoryPoints
    t = np.arange(1, int(TRAJECTORY_S / 0.004) + 1) * 0.004
    wave = np.sin(2.0 * t)[:, None] * np.full(6, 0.1)
    points = TrajectoryPoints(None, t, q + wave, 0.2 * np.cos(2.0 * t)[:, None] * np.ones(6),
                              -0.4 * wave, np.ones(len(t), bool), np.ones(len(t), bool))
    stepper = PhysicsStepper(model, q0=q, friction=False)
    ctrl = TrajectoryController(model.joint_names, model.q_min, model.q_max, model.a_max,
                                model.j_max, q)
    ctrl.follow(points, 0.0, q, np.zeros(6))
    state = stepper.state_view
    steps = int(TRAJECTORY_S / stepper.dt) - 10
    start = time.perf_counter()
    for _ in range(steps // 4):
        left = 4
        while left:
            if native:
                left -= ctrl.native_steps(stepper, left, gains)
                if not left:
                    break
            ref = ctrl.reference_at(stepper.t, state)
            stepper.servo_steps(1, ref.qv, ref.a, ref.tau_ff, gains)
            left -= 1
    return (time.perf_counter() - start) / (steps // 4 * 4) * 1e6


def run_core(report: Callable[[str], object] = print) -> CoreBenchmark:
    """Measure the core and report one line per figure through ``report``."""
    model = default_model()
    dynamics = Dynamics(model)
    rng = np.random.default_rng(SEED)
    q = rng.uniform(0.5 * model.q_min, 0.5 * model.q_max)
    v = rng.uniform(-model.v_max, model.v_max)
    a = rng.uniform(-model.a_max, model.a_max)
    pin_model = dynamics.pinocchio_model()
    pin_data = pin_model.createData()
    tau = dynamics.inverse_dynamics(q, v, a)

    rne_us = _per_call_us(lambda: rne_inverse_dynamics(model, q, v, a), 200)
    lagrange_us = _per_call_us(lambda: lagrange_inverse_dynamics(model, q, v, a), 100)
    fast_us = _per_call_us(lambda: dynamics.inverse_dynamics(q, v, a), 100_000)
    rnea_us = _per_call_us(lambda: pin.rnea(pin_model, pin_data, q, v, a), 100_000)
    forward_us = _per_call_us(lambda: dynamics.forward_dynamics(q, v, tau), 100_000)
    aba_us = _per_call_us(lambda: pin.aba(pin_model, pin_data, q, v, tau), 100_000)

    duration = SIMULATED_STEPS * 1e-3
    simulate_rates = [
        _steps_per_s(lambda m=method: dynamics.simulate(q, np.zeros(6), np.zeros(6), duration,
                                                        1e-3, method=m), SIMULATED_STEPS)
        for method in ("rk4", "semi_implicit_euler")]
    hold = dynamics.gravity_torques
    stepper_rates = []
    for method in ("rk4", "semi_implicit_euler"):
        stepper = PhysicsStepper(model, method=method)
        stepper_rates.append(_steps_per_s(lambda s=stepper: _stepper_run(s, q, hold),
                                          SIMULATED_STEPS))
    resting = np.zeros(6)
    resting[1] = model.q_max[1]
    contact = PhysicsStepper(model)
    push = np.zeros(6)
    push[1] = model.tau_max[1]
    contact_rate = _steps_per_s(lambda: _stepper_run(contact, resting, lambda _: push),
                                SIMULATED_STEPS)

    servo_us = {}
    gains = np.repeat([ServoGains().kp, ServoGains().kd], 6)
    ref = np.concatenate([q, np.zeros(6)])
    for method in ("semi_implicit_euler", "rk4"):
        pair = [PhysicsStepper(model, method=method, q0=q, native=n) for n in (True, False)]
        servo_us[method] = tuple(_per_call_us(
            lambda s=s: s.servo_steps(1, ref, None, None, gains), 20_000) for s in pair)
    batch = PhysicsStepper(model, method="semi_implicit_euler", q0=q)
    hold_batch_us = _per_call_us(lambda: batch.servo_steps(4, ref, None, None, gains),
                                 5_000) / 4
    trajectory_us = tuple(min(_trajectory_step_us(model, q, gains, native)
                              for _ in range(3)) for native in (True, False))

    result = CoreBenchmark(
        rne_us=rne_us, lagrange_us=lagrange_us, inverse_dynamics_us=fast_us,
        pin_rnea_us=rnea_us, forward_dynamics_us=forward_us, pin_aba_us=aba_us,
        simulate_rk4_steps_per_s=simulate_rates[0],
        simulate_semi_implicit_steps_per_s=simulate_rates[1],
        stepper_rk4_steps_per_s=stepper_rates[0],
        stepper_semi_implicit_steps_per_s=stepper_rates[1],
        stepper_contact_rk4_steps_per_s=contact_rate, servo_step_us=servo_us,
        hold_batch_us=hold_batch_us, trajectory_step_us=trajectory_us)
    rows = [
        ("inverse dynamics per call", None, ""),
        ("RNE written out (rne.py)", rne_us, "us"),
        ("Euler-Lagrange (lagrange.py)", lagrange_us, "us"),
        ("fast path Dynamics.inverse_dynamics", fast_us,
         f"us  ({fast_us / rnea_us:.2f} x pin.rnea)"),
        ("raw pin.rnea (baseline)", rnea_us, "us"),
        ("forward dynamics per call", None, ""),
        ("Dynamics.forward_dynamics", forward_us, f"us  ({forward_us / aba_us:.2f} x pin.aba)"),
        ("raw pin.aba", aba_us, "us"),
        ("simulation, dt = 1 ms", None, ""),
        ("Dynamics.simulate rk4", simulate_rates[0], "steps/s"),
        ("Dynamics.simulate semi-implicit Euler", simulate_rates[1], "steps/s"),
        ("PhysicsStepper rk4, gravity hold", stepper_rates[0], "steps/s"),
        ("PhysicsStepper semi-implicit, gravity hold", stepper_rates[1], "steps/s"),
        ("PhysicsStepper rk4, pushed on an end stop", contact_rate,
         f"steps/s  ({contact.contact_substeps} substeps per step)"),
        ("physics step (sim_robot: computed-torque servo + step, dt = 1 ms)", None, ""),
        *[(f"{method}: C kernel", c_us, f"us  (Python with Pinocchio {py_us:.2f} us: "
           f"{py_us / c_us:.1f}x)") for method, (c_us, py_us) in servo_us.items()],
        ("semi_implicit_euler: C, holding, 4 steps a call", hold_batch_us, "us per step"),
        ("rk4, following a trajectory (controller + servo + step)", trajectory_us[0],
         f"us  (reference_at in Python {trajectory_us[1]:.2f} us: "
         f"{trajectory_us[1] / trajectory_us[0]:.1f}x)"),
    ]
    for label, value, unit in rows:
        report(f"{label}:" if value is None else f"  {label:<44}{value:12.2f} {unit}")
    verdict = "PASS" if result.fast_path_passed else "FAIL"
    report(f"target: fast path <= {FAST_PATH_TARGET_US:.1f} us per call: {verdict} "
           f"({fast_us:.2f} us)")
    speedup = min(py_us / c_us for c_us, py_us in servo_us.values())
    report(f"target: C physics step >= {NATIVE_SPEEDUP_TARGET:.0f}x the Python step: "
           f"{'PASS' if speedup >= NATIVE_SPEEDUP_TARGET else 'FAIL'} ({speedup:.1f}x)")
    return result


if __name__ == "__main__":
    run_core()
