"""The physics step in C (kr6_dynamics._physics_kernel) against its references: Pinocchio's
aba and rnea, and PhysicsStepper's Python step (``native=False``)."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from kr6_description.model import default_model
from kr6_dynamics._physics_kernel import Chain
from kr6_dynamics.physics import PhysicsStepper, SimulationDivergedError
from kr6_dynamics.servo import ServoGains

SEED = 20261223
SAMPLES = 1000
#: Relative agreement of ABA / RNEA with Pinocchio (different operation order).
DYNAMICS_RTOL = 1e-12
#: Agreement of C and Python steps after seconds of simulation (rad, rad/s).
STATE_TOL = 1e-9
GAINS = ServoGains()
PD = np.repeat([GAINS.kp, GAINS.kd], 6)
Q0 = np.array([0.3, -1.2, 1.4, 0.2, 0.9, -0.4])


@pytest.mark.parametrize("tool", [None, "milling_spindle"])
@pytest.mark.parametrize("rotor_inertia", [True, False])
@pytest.mark.parametrize("gravity", [None, (1.0, -2.0, 3.0)])
def test_aba_and_rnea_equal_pinocchio(tool, rotor_inertia, gravity):
    stepper = PhysicsStepper(tool=tool, rotor_inertia=rotor_inertia, gravity=gravity)
    assert stepper.native
    kernel, model = stepper._kernel, stepper._pin
    data = model.createData()
    rng = np.random.default_rng(SEED)
    out = np.empty(6)
    for _ in range(SAMPLES):
        q, v = rng.uniform(-math.pi, math.pi, 6), rng.uniform(-6.0, 6.0, 6)
        tau, a = rng.uniform(-800.0, 800.0, 6), rng.uniform(-30.0, 30.0, 6)
        kernel.aba(q, v, tau, out)
        expected = pin.aba(model, data, q, v, tau)
        np.testing.assert_allclose(out, expected, rtol=0,
                                   atol=DYNAMICS_RTOL * max(1.0, np.abs(expected).max()))
        kernel.rnea(q, v, a, out)
        expected = pin.rnea(model, data, q, v, a)
        np.testing.assert_allclose(out, expected, rtol=0,
                                   atol=DYNAMICS_RTOL * max(1.0, np.abs(expected).max()))


def pair(**kw):
    native = PhysicsStepper(q0=Q0, **kw)
    python = PhysicsStepper(q0=Q0, native=False, **kw)
    assert native.native and not python.native
    return native, python


def assert_same_state(a, b):
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=STATE_TOL)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=STATE_TOL)
    np.testing.assert_allclose(a.effort, b.effort, rtol=0, atol=1e-6)
    assert a.t == b.t
    assert a._beyond == b._beyond


@pytest.mark.parametrize("method", ["semi_implicit_euler", "rk4"])
def test_servo_steps_follow_the_python_step(method):
    """Computed torque toward a moving reference with feed-forward, then a hold in
    batches: the C path and the Python path stay together."""
    native, python = pair(method=method)
    a_ref, tau_ff = np.full(6, 0.5), np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.1])
    for k in range(1500):
        ref_qv = np.concatenate([Q0 + 0.3 * math.sin(k * 1e-3), np.full(6, 0.1)])
        for stepper in (native, python):
            stepper.servo_steps(1, ref_qv, a_ref, tau_ff, PD)
    assert_same_state(native, python)
    hold = np.concatenate([Q0, np.zeros(6)])
    for _ in range(250):
        for stepper in (native, python):
            stepper.servo_steps(4, hold, None, None, PD)
    assert_same_state(native, python)
    np.testing.assert_allclose(native.q, Q0, atol=1e-6)


@pytest.mark.parametrize("method", ["semi_implicit_euler", "rk4"])
@pytest.mark.parametrize("saturate, end_stops", [(True, True), (False, True), (True, False)])
def test_torque_steps_into_a_stop_follow_the_python_step(method, saturate, end_stops):
    """The full drive torque held on A1 and A6 (speed limiter, then the stop's contact
    substeps) and a torque above tau_max: both paths agree step by step."""
    native, python = pair(method=method, saturate=saturate, end_stops=end_stops)
    tau_max = default_model().tau_max
    tau = np.array([1.5 * tau_max[0], 0.0, 0.0, 0.0, 0.0, -tau_max[5]])
    beyond_seen = False
    for _ in range(1500):
        for stepper in (native, python):
            stepper.step_unchecked(tau)
        assert native._beyond == python._beyond
        beyond_seen |= native._beyond
    assert_same_state(native, python)
    if end_stops:
        assert beyond_seen, "the run never reached a stop: it did not test the contact steps"


def test_a_wrench_or_friction_takes_the_python_step():
    stepper = PhysicsStepper(q0=Q0)
    python = PhysicsStepper(q0=Q0, native=False)
    wrench = np.array([10.0, 0.0, -5.0, 0.0, 1.0, 0.0])
    for _ in range(100):
        stepper.step_unchecked(np.zeros(6), wrench)
        python.step_unchecked(np.zeros(6), wrench)
    np.testing.assert_array_equal(stepper.q, python.q)
    rubbing = dataclasses.replace(default_model(), viscous_friction=np.full(6, 2.0))
    assert not PhysicsStepper(model=rubbing, q0=Q0).native
    assert PhysicsStepper(model=rubbing, q0=Q0, friction=False).native


def test_divergence_keeps_the_state_and_the_steps_before():
    stepper = PhysicsStepper(q0=Q0)
    hold = np.concatenate([Q0, np.zeros(6)])
    stepper.servo_steps(3, hold, None, None, PD)
    before, t = stepper.q, stepper.t
    with pytest.raises(SimulationDivergedError):
        stepper.step_unchecked(np.full(6, np.nan))
    np.testing.assert_array_equal(stepper.q, before)
    bad = hold.copy()
    bad[2] = np.inf
    with pytest.raises(SimulationDivergedError):
        stepper.servo_steps(5, bad, None, None, PD)
    np.testing.assert_array_equal(stepper.q, before)
    assert stepper.t == t
    stepper.servo_steps(2, hold, None, None, PD)
    assert stepper.t == pytest.approx(t + 2 * stepper.dt)


def test_the_kernel_refuses_wrong_buffers():
    stepper = PhysicsStepper()
    constants = np.array(stepper._kernel_constants())
    with pytest.raises(ValueError, match="constants"):
        Chain(constants[:-1], np.zeros(12), np.zeros(6))
    with pytest.raises(TypeError):
        Chain(list(constants), np.zeros(12), np.zeros(6))
    with pytest.raises(ValueError, match="state"):
        Chain(constants, np.zeros(12, dtype=np.float32), np.zeros(6))
    with pytest.raises(ValueError, match="drive"):
        Chain(constants, np.zeros(12), np.zeros(7))
    with pytest.raises(BufferError):
        Chain(constants, np.zeros(12), b"\0" * 48)
    kernel = stepper._kernel
    with pytest.raises(ValueError, match="tau"):
        kernel.step(np.zeros(5), 1e-3)
    with pytest.raises(ValueError):
        kernel.aba(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)[::2])


def test_pack_state_fills_the_joint_state_that_rclpy_would_serialize():
    """sim_robot's /joint_states: the template of joint_state_layout filled by pack_state
    read back by rclpy as the JointState of the same names, stamp (seconds_to_time of
    the same seconds, roundings to a whole second included) and values."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from kr6_description.ros.conversions import joint_state_layout, seconds_to_time
    from kr6_dynamics._physics_kernel import pack_state

    names = list(default_model().joint_names)
    buf, offsets = joint_state_layout(names)
    rng = np.random.default_rng(SEED + 5)
    times = [0.0, 1.0, 12.9999999997, 41.0000000004, 1.7e9 + 0.123456789, 3.0000000005,
             *rng.uniform(0.0, 2e9, 50)]
    for seconds in times:
        x, drive = rng.normal(size=12), rng.normal(size=6) * 100.0
        pack_state(buf, offsets, float(seconds), x, drive)
        msg = deserialize_message(bytes(buf), JointState)
        assert msg.header.stamp == seconds_to_time(float(seconds)), seconds
        assert list(msg.name) == names and msg.header.frame_id == ""
        assert list(msg.position) == x[:6].tolist() and list(msg.velocity) == x[6:].tolist()
        assert list(msg.effort) == drive.tolist()
    with pytest.raises(ValueError, match="outside"):
        pack_state(buf[:-8], offsets, 1.0, np.zeros(12), np.zeros(6))
    with pytest.raises(ValueError, match="range"):
        pack_state(buf, offsets, -1.0, np.zeros(12), np.zeros(6))
    with pytest.raises(ValueError, match="x"):
        pack_state(buf, offsets, 1.0, np.zeros(6), np.zeros(6))
