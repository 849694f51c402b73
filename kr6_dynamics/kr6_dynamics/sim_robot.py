"""Node ``sim_robot``: the simulated KR 6-2, integrating its forward dynamics at 1 kHz.

Inputs (the last one to arrive decides the mode):

* torque mode — ``/kr6/effort_command`` (std_msgs/Float64MultiArray, 6 torques, N*m);
* position mode — ``/kr6/joint_setpoint`` (sensor_msgs/JointState: position, optional
  velocity and effort feed-forward, stamped), played back by the servo of
  :mod:`kr6_dynamics.servo` (computed-torque control at the physics rate).

Like a real controller it saturates torque at the drive limits and stops hard at the
joint limits (:mod:`kr6_dynamics.physics`), and brakes and holds when the commands stop:
in torque mode when none came for ``watchdog_timeout`` (it holds where it is); in
position mode as soon as playback reaches the newest setpoint (it holds there; a
setpoint stamped more than ``watchdog_timeout`` after the newest one starts a new
stream). The position watchdog works on stamps, not arrivals, so a host stall of this
process, after which the physics catches up before the queued setpoints are read, never
trips it nor makes the reference jump. Output: ``/joint_states`` (position, velocity,
effort = applied drive torque) at ``publish_rate``; ``/kr6/sim/status``
(diagnostic_msgs/DiagnosticArray, 1 Hz: real-time factor, overruns, stalls); optionally
``/clock``. Services: ``/kr6/sim/reset`` (std_srvs/Trigger) and ``/kr6/sim/set_state``
(kr6_interfaces/SetJointState).

Clocks: ``realtime`` (wall-paced by absolute time: after a host stall it runs the
missed steps back to back, never skipping one, and counts the stall), ``fast`` (as fast
as possible) and ``lockstep`` (each command advances ``lockstep_steps`` physics steps,
then publishes: the same inputs give bit-identical states; its command queues hold 1,000,
so a burst -- a replay catching up after a host stall -- is stepped whole).

Integrator (parameter ``integrator``): ``semi_implicit_euler`` by default, ``rk4`` on
request. Semi-implicit Euler costs one forward dynamics (ABA) per step against RK4's
four; that is what takes ``fast`` past 50x real time at 1 kHz physics publishing at
250 Hz (2-core development host: 61-65x with every /joint_states message delivered to
a consumer that takes them in batches like the recorder, 48x next to a per-message
Python callback subscriber, which itself takes only about 6,000 messages/s; RK4
31-37x). It is first order.
Under the servo (position and hold modes) it follows RK4 to about 1e-4 rad (0.5 Hz
joint sweeps), and the end stops are as accurate as with RK4, a step touching a stop
being redone in contact substeps (:mod:`kr6_dynamics.physics`, overshoot within
0.5 deg tested with both). A freely swinging arm (torque mode, no friction) slowly
gains energy, about 0.03 % of its kinetic energy per second: the method steps v, not
the momentum M(q) v, so it is not symplectic here. Choose ``rk4`` for such studies.

Hot path, about 9 us per step: the servo works in place on preallocated buffers and on
read-only views of the live state (:meth:`SimRobot._servo_torques`), the physics step
skips re-validating the node's own arrays (``PhysicsStepper.step_unchecked``; commands
are validated when they arrive), and /joint_states messages are reused; in ``fast``
mode they leave in bursts of ``FAST_PUBLISH_BURST``, each with its own stamp.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor)
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from kr6_description.ros.node_main import run_node
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import (MessageConversionError, q_from_joint_state,
                                             seconds_to_time, time_to_seconds,
                                             vector_from_field)
from kr6_dynamics.dynamics import Dynamics, InvalidDynamicsInputError
from kr6_dynamics.physics import PhysicsStepper, SimulationDivergedError
from kr6_dynamics.servo import Reference, ServoGains, SetpointStream, Watchdog
from kr6_interfaces.srv import SetJointState

CLOCK_MODES = ("realtime", "fast", "lockstep")
STATUS_TOPIC = "/kr6/sim/status"
#: A step that starts this late (s) is counted as an overrun; beyond STALL_S a stall.
OVERRUN_S = 1e-3
STALL_S = 10e-3
#: Fast clock: /joint_states (and /clock) leave in bursts of this many messages, each
#: with its own simulated stamp (so a message is up to 64 ms of simulated time, 1.3 ms
#: of wall time at 50x, late). A publish costs about 5 us here without a subscriber and
#: about 20 us with a Python one; in bursts the subscriber takes more messages per
#: wake-up and leaves the physics thread more CPU: fast mode runs about 15 % faster on
#: the 2-core benchmark host.
FAST_PUBLISH_BURST = 16


@dataclass
class Timing:
    """Real-time accounting of the physics loop (wall seconds)."""

    started_wall: float = 0.0
    steps: int = 0
    overruns: int = 0
    stalls: int = 0
    worst_lag: float = 0.0
    lags: list[float] = field(default_factory=list)


class SimRobot(Node):
    """Declares parameters, creates endpoints; the physics runs in :meth:`_physics_step`."""

    def __init__(self) -> None:
        super().__init__("sim_robot")
        p = self._declare_parameters()
        self._clock_mode = p["clock"]
        self._dt = 1.0 / p["physics_rate"]
        self._publish_every = max(1, round(p["physics_rate"] / p["publish_rate"]))
        self._lockstep_steps = p["lockstep_steps"]
        self._watchdog_on = self._clock_mode != "lockstep"
        self._publish_clock = p["publish_clock"]
        self._dynamics = Dynamics()
        self._model = self._dynamics.model
        self._joint_names = list(self._model.joint_names)
        self._q0 = np.array(p["initial_positions"], dtype=float)
        self._physics = PhysicsStepper(dt=self._dt, method=p["integrator"], q0=self._q0)
        self._gains = ServoGains(p["servo_bandwidth"], p["servo_damping"])
        self._stream = SetpointStream(p["setpoint_delay"])
        self._watchdog = Watchdog(p["watchdog_timeout"])
        self._lock = threading.Lock()
        self._mode = "hold"
        self._hold = self._q0.copy()
        self._hold_reference = Reference.hold(self._hold)
        self._effort_cmd = np.zeros(6)
        # Controller scratch (physics thread): the state [q; v] is a live view, the PD
        # gains act on the stacked errors [q_ref - q; v_ref - v] in one operation.
        self._torques = self._dynamics.torque_function()
        self._state = self._physics.state_view
        self._q, self._v = self._state[:6], self._state[6:]
        self._pd_gains = np.repeat([self._gains.kp, self._gains.kd], 6)
        self._errors = np.empty(12)
        self._q_error, self._v_error = self._errors[:6], self._errors[6:]
        self._a_cmd = np.empty(6)
        self._js_msg = JointState(name=self._joint_names)
        self._burst = [(JointState(name=self._joint_names), Clock())
                       for _ in range(FAST_PUBLISH_BURST)]
        self._timing = Timing()
        self._ros_t0 = self.get_clock().now().nanoseconds * 1e-9
        self._js_pub = self.create_publisher(JointState, names.JOINT_STATES, qos.STATE)
        self._status_pub = self.create_publisher(DiagnosticArray, STATUS_TOPIC, qos.STATE)
        self._clock_pub = (self.create_publisher(Clock, names.CLOCK, qos.CLOCK)
                           if self._publish_clock else None)
        command_qos = qos.LOCKSTEP_COMMAND if self._clock_mode == "lockstep" else qos.COMMAND
        self.create_subscription(Float64MultiArray, names.EFFORT_COMMAND, self._on_effort,
                                 command_qos)
        self.create_subscription(JointState, names.JOINT_SETPOINT, self._on_setpoint,
                                 command_qos)
        self.create_service(Trigger, names.SIM_RESET, self._on_reset)
        self.create_service(SetJointState, names.SIM_SET_STATE, self._on_set_state)
        self.create_timer(1.0, self._publish_status)
        self._running = True
        self._thread: threading.Thread | None = None
        self._publish_state()
        if self._clock_mode != "lockstep":
            self._thread = threading.Thread(target=self._run, name="sim_robot_physics",
                                            daemon=True)
            self._thread.start()
        self.get_logger().info(
            f"{self._clock_mode} clock, physics {1 / self._dt:.0f} Hz "
            f"({p['integrator']}), /joint_states every {self._publish_every} steps")

    def _declare_parameters(self) -> dict:
        def desc(text: str, **kw) -> ParameterDescriptor:
            return ParameterDescriptor(description=text, read_only=True, **kw)
        specs = {
            "clock": ("realtime", desc("realtime | fast | lockstep")),
            "physics_rate": (1000.0, desc("Physics steps per simulated second (Hz)",
                                          floating_point_range=[FloatingPointRange(
                                              from_value=100.0, to_value=20000.0)])),
            "publish_rate": (250.0, desc("/joint_states rate (Hz, simulated time)",
                                         floating_point_range=[FloatingPointRange(
                                             from_value=1.0, to_value=20000.0)])),
            "integrator": ("semi_implicit_euler", desc(
                "semi_implicit_euler (default: first order, one forward dynamics per step, "
                "~50x real time in fast mode; a free-swinging arm gains ~0.03 %/s energy) "
                "| rk4 (4th order, four per step, ~30-35x)")),
            "initial_positions": ([0.0, 0.0, 0.0, 0.0, 1.5707963267948966, 0.0],
                                  desc("Initial joint positions (rad), joint_a1..a6; "
                                       "default: the start of the thesis's appendix B7")),
            "watchdog_timeout": (0.1, desc("Brake and hold after this long without a "
                                           "command (s)")),
            "setpoint_delay": (0.1, desc("Stamped setpoints are played this far behind "
                                          "their stamps (s)")),
            "servo_bandwidth": (15.0, desc("Closed-loop bandwidth of the joint servo (Hz)")),
            "servo_damping": (1.0, desc("Damping ratio of the joint servo")),
            "lockstep_steps": (4, desc("Physics steps per command in lockstep mode",
                                       integer_range=[IntegerRange(from_value=1,
                                                                   to_value=1000, step=1)])),
            "publish_clock": (False, desc("Publish /clock (simulated time)")),
        }
        values = {name: self.declare_parameter(name, default, descriptor).value
                  for name, (default, descriptor) in specs.items()}
        if values["clock"] not in CLOCK_MODES:
            raise ValueError(f"clock: '{values['clock']}' is not one of {CLOCK_MODES}")
        return values

    # --- inputs (executor thread) -------------------------------------------------------
    def _sim_now(self) -> float:
        return self._physics.t

    def _on_effort(self, msg: Float64MultiArray) -> None:
        try:
            tau = vector_from_field(msg.data, "data")
            if len(msg.data) == 0:
                raise MessageConversionError("data", "expected 6 values, got 0")
        except MessageConversionError as exc:
            self.get_logger().warning(f"{names.EFFORT_COMMAND} rejected: {exc}",
                                      throttle_duration_sec=1.0)
            return
        with self._lock:
            self._mode = "torque"
            self._effort_cmd = tau
            self._watchdog.feed(self._sim_now())
            self._stream.clear()
            self._lockstep_advance()

    def _on_setpoint(self, msg: JointState) -> None:
        try:
            q = q_from_joint_state(msg, self._joint_names, "setpoint")
            v = vector_from_field(msg.velocity, "setpoint.velocity") if msg.velocity else None
            tau = vector_from_field(msg.effort, "setpoint.effort") if msg.effort else None
            if msg.name and (v is not None or tau is not None):
                order = [list(msg.name).index(n) for n in self._joint_names]
                v = None if v is None else v[order]
                tau = None if tau is None else tau[order]
        except MessageConversionError as exc:
            self.get_logger().warning(f"{names.JOINT_SETPOINT} rejected: {exc}",
                                      throttle_duration_sec=1.0)
            return
        stamp = time_to_seconds(msg.header.stamp)
        with self._lock:
            now = self._sim_now()
            stamped = stamp != 0.0 and self._clock_mode != "lockstep"
            t_stamp = stamp - self._ros_t0 if stamped else now - 1.0
            gap = t_stamp - self._stream.newest_stamp
            if self._mode != "position" or not stamped or gap > self._watchdog.timeout:
                self._stream.clear()
            self._mode = "position"
            self._stream.push(t_stamp, q, v, tau)
            self._hold = q
            self._watchdog.feed(now)
            self._lockstep_advance()

    def _lockstep_advance(self) -> None:
        if self._clock_mode == "lockstep":
            for _ in range(self._lockstep_steps):
                self._physics_step()
            self._publish_state()

    def _on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._physics.reset(self._q0, t=self._physics.t)
            self._enter_hold(self._q0)
        res.success, res.message = True, "state reset to initial_positions, holding"
        return res

    def _on_set_state(self, req: SetJointState.Request,
                      res: SetJointState.Response) -> SetJointState.Response:
        try:
            q = q_from_joint_state(req.state, self._joint_names, "state")
            v = vector_from_field(req.state.velocity, "state.velocity")
            if req.state.name and req.state.velocity:
                v = v[[list(req.state.name).index(n) for n in self._joint_names]]
            with self._lock:
                self._physics.reset(q, v, t=self._physics.t)
                self._enter_hold(q)
        except (MessageConversionError, InvalidDynamicsInputError) as exc:
            res.success, res.message = False, str(exc)
            return res
        res.success, res.message = True, "state set, holding"
        return res

    def _enter_hold(self, q: np.ndarray) -> None:
        self._mode = "hold"
        self._hold = np.array(q, dtype=float)
        self._hold_reference = Reference.hold(self._hold)
        self._stream.clear()
        self._watchdog.tripped = True

    # --- physics (physics thread, or executor thread in lockstep) ------------------------
    def _physics_step(self) -> None:
        """One physics step of dt (caller holds the lock): servo, then the physics.

        The hot path of the node (see :meth:`_servo_torques`); it steps the physics with
        ``step_unchecked``, the arrays being the node's own (commands were checked on
        arrival).
        """
        physics = self._physics
        if self._watchdog_on and self._mode == "torque" and self._watchdog.check(physics.t):
            last = self._hold if self._mode == "position" else physics.q
            self._enter_hold(last)
        mode = self._mode
        if mode == "torque":
            tau = self._effort_cmd
        elif mode == "position":
            ref = self._stream.sample(physics.t, self._dt)
            tau = self._servo_torques(Reference.hold(self._hold) if ref is None else ref)
        else:
            tau = self._hold_torques()
        try:
            physics.step_unchecked(tau)
        except SimulationDivergedError as exc:
            self.get_logger().error(f"{exc}; holding", throttle_duration_sec=1.0)
            self._enter_hold(physics.q)
        self._timing.steps += 1

    def _servo_torques(self, ref: Reference) -> np.ndarray:
        """Computed-torque control, in place on preallocated buffers::

            tau = ID(q, v, a_ref + kp (q_ref - q) + kd (v_ref - v)) + tau_ff

        with ID the torques of :meth:`Dynamics.inverse_dynamics` (through
        :meth:`Dynamics.torque_function`, N*m); ``ref`` may be the stream's own buffer.
        """
        errors = self._errors
        np.subtract(ref.qv, self._state, out=errors)
        errors *= self._pd_gains
        a_cmd = self._a_cmd
        np.add(ref.a, self._q_error, out=a_cmd)
        a_cmd += self._v_error
        tau = self._torques(self._q, self._v, a_cmd)
        tau += ref.tau_ff
        return tau

    def _hold_torques(self) -> np.ndarray:
        """:meth:`_servo_torques` for the hold reference, without adding its zero a, tau_ff."""
        errors = self._errors
        np.subtract(self._hold_reference.qv, self._state, out=errors)
        errors *= self._pd_gains
        np.add(self._q_error, self._v_error, out=self._a_cmd)
        return self._torques(self._q, self._v, self._a_cmd)

    def _fill_state(self, msg: JointState) -> Time:
        """Write the current state into ``msg`` (a reused message); returns its stamp."""
        stamp = seconds_to_time(self._ros_t0 + self._physics.t)
        msg.header.stamp = stamp
        state = self._state.tolist()
        msg.position = state[:6]
        msg.velocity = state[6:]
        msg.effort = self._physics.effort_view.tolist()
        return stamp

    def _publish_state(self) -> None:
        """/joint_states (and /clock) now, from one reused message."""
        stamp = self._fill_state(self._js_msg)
        self._js_pub.publish(self._js_msg)
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))

    def _publish_burst(self, count: int) -> None:
        """Publish the first ``count`` messages of the burst buffer, in order."""
        for msg, clock in self._burst[:count]:
            self._js_pub.publish(msg)
            if self._clock_pub is not None:
                self._clock_pub.publish(clock)

    def _run(self) -> None:
        timing = self._timing
        timing.started_wall = time.monotonic()
        with self._lock:
            self._ros_t0 = self.get_clock().now().nanoseconds * 1e-9 - self._physics.t
        if self._clock_mode == "fast":
            self._run_fast()
        else:
            self._run_realtime()

    def _run_fast(self) -> None:
        """As fast as possible: one lock per publish period, messages sent in bursts."""
        staged = 0
        while self._running:
            with self._lock:
                for _ in range(self._publish_every):
                    self._physics_step()
                msg, clock = self._burst[staged]
                stamp = self._fill_state(msg)
                if self._clock_pub is not None:
                    clock.clock = stamp
            staged += 1
            if staged == FAST_PUBLISH_BURST:
                self._publish_burst(staged)
                staged = 0
        self._publish_burst(staged)

    def _run_realtime(self) -> None:
        """Paced by absolute wall time; publishes every ``publish_every`` steps."""
        timing = self._timing
        k = 0
        while self._running:
            target = timing.started_wall + k * self._dt
            lag = time.monotonic() - target
            if lag < 0:
                time.sleep(-lag)
            else:
                timing.worst_lag = max(timing.worst_lag, lag)
                if lag > OVERRUN_S:
                    timing.overruns += 1
                if lag > STALL_S and (not timing.lags or timing.lags[-1] <= STALL_S):
                    timing.stalls += 1
                    self.get_logger().warning(
                        f"host stall: {lag * 1e3:.1f} ms behind, catching up "
                        f"(stall {timing.stalls})", throttle_duration_sec=5.0)
            timing.lags.append(max(lag, 0.0))
            if len(timing.lags) > 100_000:
                del timing.lags[:50_000]
            with self._lock:
                self._physics_step()
                k += 1
                if k % self._publish_every == 0:
                    self._publish_state()
            if lag > OVERRUN_S:
                time.sleep(0)

    def real_time_factor(self) -> float:
        wall = time.monotonic() - self._timing.started_wall
        return self._timing.steps * self._dt / wall if wall > 0 else 0.0

    def _publish_status(self) -> None:
        timing = self._timing
        lags = np.array(timing.lags[-10_000:]) if timing.lags else np.zeros(1)
        values = {
            "clock": self._clock_mode, "mode": self._mode,
            "sim_time": f"{self._physics.t:.6f}", "steps": str(timing.steps),
            "real_time_factor": f"{self.real_time_factor():.6f}",
            "overruns": str(timing.overruns), "stalls": str(timing.stalls),
            "worst_lag_ms": f"{timing.worst_lag * 1e3:.3f}",
            "p99_lag_ms": f"{np.percentile(lags, 99) * 1e3:.3f}",
            "setpoint_paused_s": f"{self._stream.paused_time:.6f}",
        }
        status = DiagnosticStatus(name="sim_robot", hardware_id="kr6_2",
                                  level=DiagnosticStatus.OK, message=self._mode,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(array)

    def destroy_node(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        super().destroy_node()


#: GIL hand-over interval (s): after a host stall the physics thread catches up in a
#: tight loop, and the executor thread must still get in to queue the setpoints that
#: arrived meanwhile (CPython's default is 5 ms).
GIL_SWITCH_INTERVAL_S = 0.0005


def main(args: list[str] | None = None) -> None:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    run_node(SimRobot, args)

if __name__ == "__main__":
    main()
