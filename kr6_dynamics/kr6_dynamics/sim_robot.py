"""Node ``sim_robot``: the simulated KR 6-2, integrating its forward dynamics at 1 kHz.

It hosts a joint_trajectory_controller (as gz_ros2_control hosts the controllers inside
the simulator), with ros2_controllers' names and behaviour (:mod:`kr6_dynamics.
joint_trajectory`): action ``joint_trajectory_controller/follow_joint_trajectory``
(control_msgs/FollowJointTrajectory), topic ``joint_trajectory_controller/
joint_trajectory`` (trajectory_msgs/JointTrajectory), state ``joint_trajectory_
controller/controller_state`` (control_msgs/JointTrajectoryControllerState) and service
``joint_trajectory_controller/query_state`` (control_msgs/QueryTrajectoryState); and
ros2_control's ``controller_manager/*`` services for it and its joint_state_broadcaster
(:mod:`kr6_dynamics.controller_manager`). The
trajectory is sampled inside the physics loop, once per physics step, and tracked by
the computed-torque servo of :mod:`kr6_dynamics.servo`. Torque mode:
``/kr6/effort_command`` (std_msgs/Float64MultiArray, 6 N*m; the last input decides).

Like a real controller it saturates torque at the drive limits and stops hard at the
joint limits (:mod:`kr6_dynamics.physics`); in torque mode it brakes and holds when no
command came for ``watchdog_timeout``. A bad trajectory is refused before anything
moves: the action answers with the result code and an ``error_string`` that says what
was wrong (ros2_controllers rejects such goals without a result; kr6 accepts and
aborts them at once so that the client learns why), a bad topic message is logged.
Output: ``/joint_states`` (position, velocity, effort = applied drive torque) at
``publish_rate``; ``/kr6/sim/status`` (diagnostic_msgs/DiagnosticArray, 1 Hz:
real-time factor, steps, stalls, clamped references, and ``joint_states_subscribers``:
the readers the /joint_states writer has matched, the one side of a match no other node
can see -- a volatile writer sends a reader nothing it wrote before matching it, so
whoever must get every state of a lock-step sim, a recorder, waits for its count before
the first command); optionally ``/clock``.
Services: ``/kr6/sim/reset`` (std_srvs/Trigger), ``/kr6/sim/set_state``
(kr6_interfaces/SetJointState), ``/kr6/sim/step`` (kr6_interfaces/StepSimulation: N
physics steps of a lock-step sim, Gazebo's WorldControl multi_step).

Clocks: ``realtime`` (wall-paced by absolute time: after a host stall it runs the
missed steps back to back, never skipping one, and counts the stall; the physics thread
takes the command topics itself at each wake-up, before its steps), ``fast`` (as fast
as possible; the physics thread takes the command topics itself between bursts, so a
busy executor never lets simulated time run past a command) and ``lockstep`` (each
command advances ``lockstep_steps`` physics steps, then publishes: the same inputs give
bit-identical states; its command queues hold 1,000, so a burst -- a replay catching up
after a host stall -- is stepped whole; the ``/kr6/sim/step`` service advances it too).
``real_time_factor`` paces ``realtime`` at that many simulated seconds per wall second
(settable while running).

Simulated time: with ``publish_clock`` and ``use_sim_time`` true, ROS time is the
simulated time from 0 (as in Gazebo): stamps, ``/clock`` (at ``clock_publish_rate``; lockstep:
with every /joint_states) and the action's monitor period all run on it, so a
stack whose nodes all take ``use_sim_time`` (``./kr6 up --sim-time fast|lockstep``)
runs faster (or slower) than the wall clock with the same results. ``/kr6/sim/status``
stays on the wall clock (1 Hz): it reports how the simulation keeps up with it.

Integrator (parameter ``integrator``): ``semi_implicit_euler`` by default, ``rk4`` on
request. Semi-implicit Euler costs one forward dynamics (ABA) per step against RK4's
four; with the step in C ``fast`` runs at 1 kHz physics publishing at 250 Hz about
120x real time (2-core development host, every /joint_states message delivered to a
consumer that takes them in batches like the recorder; 75x next to a per-message
Python callback subscriber; RK4 about 70x; ``bench/bench_dynamics.py``). It is first
order.
Under the servo (position and hold modes) it follows RK4 to about 1e-4 rad (0.5 Hz
joint sweeps), and the end stops are as accurate as with RK4, a step touching a stop
being redone in contact substeps (:mod:`kr6_dynamics.physics`, overshoot within
0.5 deg tested with both). A freely swinging arm (torque mode, no friction) slowly
gains energy, about 0.03 % of its kinetic energy per second: the method steps v, not
the momentum M(q) v, so it is not symplectic here. Choose ``rk4`` for such studies.

Hot path, in C: the computed-torque servo and the physics step
(``PhysicsStepper.servo_steps``, about 5 us per step, the 4 steps of a publish period one
call while holding), and while a trajectory runs its sampling, tolerance checks and
clamping too (``TrajectoryController.native_steps``: every step that needs no decision
of Python), without re-validating the node's own arrays (commands are validated when
they arrive); /joint_states leave as CDR bytes that one kernel call fills in a template
(``pack_state``). In ``realtime`` the loop wakes every ``wake_period`` (4 ms: one publish period,
4 steps at 1 kHz) and runs the steps since (``bench/bench_motion.py`` prints the idle
CPU); the wait, the check for commands and the publish are a loop in C
(``_rcl_io.paced_run``), Python only each wake-up's steps and the wake-up that takes a
command. In ``fast`` mode messages leave in bursts of
``FAST_PUBLISH_BURST``, each with its own stamp.
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTrajectoryControllerState
from control_msgs.srv import QueryTrajectoryState
from controller_manager_msgs.msg import ControllerState, HardwareComponentState
from controller_manager_msgs.msg import HardwareInterface as HardwareInterfaceMsg
from controller_manager_msgs.srv import (CleanupController, ConfigureController,
                                         ListControllers, ListControllerTypes,
                                         ListHardwareComponents, ListHardwareInterfaces,
                                         LoadController, ReloadControllerLibraries,
                                         SetHardwareComponentState, SwitchController,
                                         UnloadController)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lifecycle_msgs.msg import State as LifecycleState
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from kr6_description.model import default_model
from kr6_description.ros.node_main import node_sleep, run_node, steady_clock
from kr6_description._rcl_io import RUN_DATA, paced_run
from kr6_description.ros.service_thread import NotForTheExecutor, take_waiting
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import (MessageConversionError, TrajectoryFields,
                                             duration_to_seconds, fill_trajectory_point,
                                             joint_state_layout, q_from_joint_state,
                                             seconds_to_time,
                                             time_to_seconds,
                                             trajectory_fields, trajectory_fields_from_cdr,
                                             vector_from_field)
from kr6_dynamics import controller_manager as cm
from kr6_dynamics._physics_kernel import pack_state
from kr6_dynamics.dynamics import Dynamics, InvalidDynamicsInputError
from kr6_dynamics.joint_trajectory import (INVALID_GOAL, SUCCESSFUL, Goal, SegmentTolerances,
                                           Tolerances, TrajectoryController,
                                           TrajectoryRejected, goal_tolerances,
                                           validate_trajectory)
from kr6_dynamics.physics import PhysicsStepper, SimulationDivergedError
from kr6_dynamics.servo import ServoGains, Watchdog
from kr6_interfaces.srv import SetJointState, StepSimulation

CLOCK_MODES = ("realtime", "fast", "lockstep")
#: A publish period that starts this late (s) is counted as an overrun; beyond STALL_S
#: a stall.
OVERRUN_S = 1e-3
STALL_S = 10e-3
#: Fast clock: /joint_states (and /clock) leave in bursts of this many messages, each
#: with its own simulated stamp (so a message is up to 64 ms of simulated time, 1.3 ms
#: of wall time at 50x, late). A publish costs about 5 us here without a subscriber and
#: about 20 us with a Python one; in bursts the subscriber takes more messages per
#: wake-up and leaves the physics thread more CPU: fast mode runs about 15 % faster on
#: the 2-core benchmark host.
FAST_PUBLISH_BURST = 16
#: /kr6/sim/step runs at most this many physics steps per request (100 s at 1 kHz).
MAX_STEPS_PER_REQUEST = 100_000
RESULT_CODES = {name: getattr(FollowJointTrajectory.Result, name) for name in (
    "SUCCESSFUL", "INVALID_GOAL", "INVALID_JOINTS", "OLD_HEADER_TIMESTAMP",
    "PATH_TOLERANCE_VIOLATED", "GOAL_TOLERANCE_VIOLATED")}
PREEMPTED_BY_GOAL = "Current goal preempted by new incoming action."
PREEMPTED_BY_TOPIC = "Current goal preempted by a trajectory on the joint_trajectory topic."


@dataclass
class Timing:
    """Real-time accounting of the physics loop (wall seconds)."""

    started_wall: float = 0.0
    steps: int = 0
    overruns: int = 0
    stalls: int = 0
    worst_lag: float = 0.0
    lags: list[float] = field(default_factory=list)

    def record(self, lag: float) -> bool:
        """Account one wake-up ``lag`` s late (<= 0: on time); True if it starts a stall."""
        stall = False
        if lag >= 0:
            self.worst_lag = max(self.worst_lag, lag)
            if lag > OVERRUN_S:
                self.overruns += 1
            if lag > STALL_S and (not self.lags or self.lags[-1] <= STALL_S):
                self.stalls += 1
                stall = True
        self.lags.append(max(lag, 0.0))
        if len(self.lags) > 100_000:
            del self.lags[:50_000]
        return stall


@dataclass(frozen=True)
class Pacing:
    """When (monotonic wall s) the realtime loop runs a physics step: step ``step0`` at
    ``wall0``, then ``step_wall`` = dt / real_time_factor per step."""

    wall0: float
    step0: int
    step_wall: float

    def due(self, step: int) -> float:
        return self.wall0 + (step - self.step0) * self.step_wall

    def with_factor(self, step: int, dt: float, factor: float) -> Pacing:
        """The same schedule up to ``step``, then ``factor`` x real time."""
        return Pacing(self.due(step), step, dt / factor)


class SimRobot(Node):
    """Declares parameters, creates endpoints; the physics runs in :meth:`_physics_step`."""

    def __init__(self) -> None:
        super().__init__("sim_robot")
        p = self._declare_parameters()
        self._clock_mode = p["clock"]
        self._dt = 1.0 / p["physics_rate"]
        self._publish_every = max(1, round(p["physics_rate"] / p["publish_rate"]))
        self._publishes_per_wake = max(1, round(p["wake_period"] * p["publish_rate"]))
        self._lockstep_steps = p["lockstep_steps"]
        self._watchdog_on = self._clock_mode != "lockstep"
        self._publish_clock = p["publish_clock"]
        self._clock_every = (1 if self._clock_mode == "lockstep"
                             else max(1, round(p["publish_rate"] / p["clock_publish_rate"])))
        self._clock_count = 0
        self._clock_msg = Clock()
        #: ROS time is the simulated time from 0 (Gazebo's convention) when this node
        #: publishes /clock and follows it.
        self._sim_time_origin = self._publish_clock and \
            self.get_parameter("use_sim_time").value
        self._pacing = Pacing(0.0, 0, self._dt / p["real_time_factor"])
        self._allow_moving_end = p["allow_nonzero_velocity_at_trajectory_end"]
        self._monitor_period = 1.0 / p["action_monitor_rate"]
        self._dynamics = Dynamics()
        self._model = model = self._dynamics.model
        self._joint_names = list(model.joint_names)
        self._q0 = np.array(p["initial_positions"], dtype=float)
        self._physics = PhysicsStepper(dt=self._dt, method=p["integrator"], q0=self._q0)
        self._gains = ServoGains(p["servo_bandwidth"], p["servo_damping"])
        self._watchdog = Watchdog(p["watchdog_timeout"])
        self._lock = threading.Lock()
        self._mode = "position"
        self._effort_cmd = np.zeros(6)
        self._controller = TrajectoryController(
            self._joint_names, model.q_min, model.q_max, model.a_max, model.j_max, self._q0,
            self._default_tolerances(p))
        #: Which controllers are active: the joint_state_broadcaster publishes
        #: /joint_states, the joint_trajectory_controller its state and takes trajectories.
        self._controllers = cm.ControllerManagerCore(self._joint_names, round(1.0 / self._dt))
        # The state [q; v] is a live view; the PD gains act on the stacked errors
        # [q_ref - q; v_ref - v].
        self._state = self._physics.state_view
        self._q, self._v = self._state[:6], self._state[6:]
        self._pd_gains = np.repeat([self._gains.kp, self._gains.kd], 6)
        self._js_cdr, self._js_offsets = joint_state_layout(self._joint_names)
        self._burst: list[tuple[bytes, float]] = []
        self._state_msg = JointTrajectoryControllerState(joint_names=self._joint_names)
        self._state_msg.speed_scaling_factor = 1.0
        self._timing = Timing()
        self._rejected = 0
        self._ros_t0 = self._ros_time_origin()
        self._js_pub = self.create_publisher(JointState, names.JOINT_STATES,
                                             qos.STATE_CONSUMER)
        self._status_pub = self.create_publisher(DiagnosticArray, names.SIM_STATUS, qos.STATE)
        self._clock_pub = (self.create_publisher(Clock, names.CLOCK, qos.CLOCK)
                           if self._publish_clock else None)
        self._jtc_state_pub = self.create_publisher(
            JointTrajectoryControllerState, names.JTC_CONTROLLER_STATE, qos.STATE)
        command_qos = qos.LOCKSTEP_COMMAND if self._clock_mode == "lockstep" else qos.COMMAND
        # The physics thread takes the command topics itself (:meth:`_take_commands`);
        # the executor in lock-step, where each command steps the simulation.
        threaded = self._clock_mode != "lockstep"
        commands = NotForTheExecutor() if threaded else None
        self._effort_sub = self.create_subscription(
            Float64MultiArray, names.EFFORT_COMMAND, self._on_effort, command_qos,
            raw=threaded, callback_group=commands)
        self._trajectory_sub = self.create_subscription(
            JointTrajectory, names.JTC_JOINT_TRAJECTORY, self._on_trajectory, qos.COMMAND,
            raw=True, callback_group=commands)
        self._action = ActionServer(
            self, FollowJointTrajectory, names.JTC_FOLLOW_JOINT_TRAJECTORY,
            execute_callback=self._execute, goal_callback=self._on_goal,
            cancel_callback=lambda _h: CancelResponse.ACCEPT, goal_service_qos_profile=qos.SERVICES,
            result_service_qos_profile=qos.SERVICES, cancel_service_qos_profile=qos.SERVICES)
        self.create_service(QueryTrajectoryState, names.JTC_QUERY_STATE, self._on_query_state,
                            qos_profile=qos.SERVICES)
        self._create_controller_manager_services()
        self.create_service(Trigger, names.SIM_RESET, self._on_reset, qos_profile=qos.SERVICES)
        self.create_service(SetJointState, names.SIM_SET_STATE, self._on_set_state,
                            qos_profile=qos.SERVICES)
        self.create_service(StepSimulation, names.SIM_STEP, self._on_step,
                            qos_profile=qos.SERVICES)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_status, clock=steady_clock())
        self._state_every = max(1, round(p["publish_rate"] / p["state_publish_rate"]))
        self._published = 0
        self._running = True
        self._thread: threading.Thread | None = None
        self._publish_state()
        if self._clock_mode != "lockstep":
            self._thread = threading.Thread(target=self._run, name="sim_robot_physics",
                                            daemon=True)
            self._thread.start()
        self.get_logger().info(
            f"{self._clock_mode} clock, physics {1 / self._dt:.0f} Hz "
            f"({p['integrator']}), /joint_states every {self._publish_every} steps, "
            f"joint_trajectory_controller for {', '.join(self._joint_names)}")

    def _declare_parameters(self) -> dict:
        def desc(text: str, **kw) -> ParameterDescriptor:
            return ParameterDescriptor(description=text, read_only=True, **kw)

        def positive(low: float, high: float) -> list[FloatingPointRange]:
            return [FloatingPointRange(from_value=low, to_value=high)]
        specs = {
            "clock": ("realtime", desc("realtime | fast | lockstep")),
            "physics_rate": (1000.0, desc("Physics steps per simulated second (Hz)",
                                          floating_point_range=positive(100.0, 20000.0))),
            "publish_rate": (250.0, desc("/joint_states rate (Hz, simulated time)",
                                         floating_point_range=positive(1.0, 20000.0))),
            "integrator": ("semi_implicit_euler", desc(
                "semi_implicit_euler (default: first order, one forward dynamics per step, "
                "~50x real time in fast mode; a free-swinging arm gains ~0.03 %/s energy) "
                "| rk4 (4th order, four per step, ~30-35x)")),
            "initial_positions": ([0.0, 0.0, 0.0, 0.0, 1.5707963267948966, 0.0],
                                  desc("Initial joint positions (rad), joint_a1..a6; "
                                       "default: the start of the thesis's appendix B7")),
            "watchdog_timeout": (0.1, desc("Torque mode: brake and hold after this long "
                                           "without an effort command (s)")),
            "servo_bandwidth": (15.0, desc("Closed-loop bandwidth of the joint servo (Hz)")),
            "servo_damping": (1.0, desc("Damping ratio of the joint servo")),
            "lockstep_steps": (4, desc("Physics steps per command in lockstep mode",
                                       integer_range=[IntegerRange(from_value=1,
                                                                   to_value=1000, step=1)])),
            "publish_clock": (False, desc("Publish /clock (simulated time)")),
            "clock_publish_rate": (250.0, desc(
                "/clock rate (Hz, simulated time; lockstep: with every /joint_states). "
                "Every node of a use_sim_time stack takes each /clock in a Python callback: "
                "in fast mode 250 Hz of simulated time is thousands per wall second",
                floating_point_range=positive(1.0, 20000.0))),
            "real_time_factor": (1.0, ParameterDescriptor(
                description="realtime clock: simulated seconds per wall second (2: twice "
                            "as fast as the wall clock; as Gazebo's real_time_factor); "
                            "may be set while running. fast runs as fast as it can",
                floating_point_range=positive(0.01, 100.0))),
            "wake_period": (0.004, desc(
                "realtime clock: the physics thread wakes this often (s) and runs the steps "
                "of the publish periods since (each /joint_states leaves with its own stamp): "
                "4 ms (one publish period) sends /joint_states evenly at 250 Hz; 8 ms sends "
                "them in pairs and saves about 1 % of a core; commands take effect up to "
                "this late",
                floating_point_range=positive(0.0001, 0.1))),
            "allow_nonzero_velocity_at_trajectory_end": (True, desc(
                "joint_trajectory_controller: accept trajectories whose last point moves "
                "(ros2_controllers' default is false; kr6's motion_server streams windows "
                "that end in motion). A trajectory that ends moving is brought to rest "
                "jerk-limited")),
            "action_monitor_rate": (20.0, desc(
                "joint_trajectory_controller: feedback and result checks (Hz)",
                floating_point_range=positive(0.1, 1000.0))),
            "state_publish_rate": (50.0, desc(
                "joint_trajectory_controller/controller_state rate (Hz)",
                floating_point_range=positive(0.1, 1000.0))),
            "constraints.stopped_velocity_tolerance": (0.01, desc(
                "Goal velocity tolerance at the end of a trajectory (rad/s)")),
            "constraints.goal_time": (0.0, desc(
                "Time tolerance for reaching the goal after its last point (s; 0: wait)")),
        }
        for joint in default_model().joint_names:
            specs[f"constraints.{joint}.trajectory"] = (0.0, desc(
                f"Path position tolerance of {joint} (rad; 0: not checked)"))
            specs[f"constraints.{joint}.goal"] = (0.0, desc(
                f"Goal position tolerance of {joint} (rad; 0: not checked)"))
        values = {name: self.declare_parameter(name, default, descriptor).value
                  for name, (default, descriptor) in specs.items()}
        if values["clock"] not in CLOCK_MODES:
            raise ValueError(f"clock: '{values['clock']}' is not one of {CLOCK_MODES}")
        for name in values:
            if name.startswith("constraints.") and not values[name] >= 0.0:
                raise ValueError(f"{name}: {values[name]} (must be >= 0)")
        return values

    def _default_tolerances(self, p: dict) -> SegmentTolerances:
        """``constraints.*`` as the controller's default tolerances (get_segment_tolerances)."""
        joints = self._joint_names
        path = np.array([p[f"constraints.{j}.trajectory"] for j in joints])
        goal = np.array([p[f"constraints.{j}.goal"] for j in joints])
        stopped = np.full(6, p["constraints.stopped_velocity_tolerance"])
        return SegmentTolerances(Tolerances(position=path),
                                 Tolerances(position=goal, velocity=stopped),
                                 p["constraints.goal_time"])

    def _ros_time_origin(self) -> float:
        """ROS time (s) of simulated time 0: 0 with a simulated clock, else now - t."""
        if self._sim_time_origin:
            return 0.0
        return self.get_clock().now().nanoseconds * 1e-9 - self._physics.t

    def _on_set_parameters(self, params) -> SetParametersResult:
        """``real_time_factor`` while running: the pacing changes from the current step."""
        for param in params:
            if param.name == "real_time_factor":
                if not param.value > 0.0:
                    return SetParametersResult(successful=False, reason="must be > 0")
                self._pacing = self._pacing.with_factor(self._timing.steps, self._dt,
                                                        float(param.value))
        return SetParametersResult(successful=True)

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
            self._end_goal(self._controller.hold(self._physics.q),
                           INVALID_GOAL, "aborted: torque commands took over")
            self._lockstep_advance()

    def _validate(self, fields: TrajectoryFields):
        """The controller's points for a trajectory message's fields (TrajectoryRejected
        if bad)."""
        joint_names, stamp, *fields = fields
        model = self._model
        return validate_trajectory(
            joint_names, None if stamp == 0.0 else stamp - self._ros_t0, *fields,
            controller_joints=self._joint_names, q_min=model.q_min, q_max=model.q_max,
            now=self._sim_now(), allow_nonzero_velocity_at_end=self._allow_moving_end)

    def _follow(self, points, goal: Goal | None, preempt_message: str) -> None:
        """Make ``points`` the running trajectory (lock held); the old goal is aborted."""
        self._mode = "position"
        self._end_goal(self._controller.follow(points, self._physics.t, self._physics.q,
                                               self._physics.v, goal),
                       INVALID_GOAL, preempt_message)

    @staticmethod
    def _end_goal(goals: list[Goal], code: str, message: str) -> None:
        for goal in goals:
            if goal.outcome is None:
                goal.outcome = (code, message)

    def _on_trajectory(self, data: bytes) -> None:
        """``topic_callback``: validate, then replace whatever runs. The message is read
        from its CDR bytes (:func:`trajectory_fields_from_cdr`: 0.4 ms for a window of
        motion_server on simulated time instead of 16 ms,
        ``bench/bench_trajectory_intake.py``)."""
        if not self._controllers.active(cm.JTC_NAME):
            self._rejected += 1
            self.get_logger().warning(f"{names.JTC_JOINT_TRAJECTORY} ignored: {cm.JTC_NAME} "
                                      f"is not active", throttle_duration_sec=1.0)
            return
        try:
            fields = trajectory_fields_from_cdr(data)
            with self._lock:
                self._follow(self._validate(fields), None, PREEMPTED_BY_TOPIC)
        except MessageConversionError as exc:
            self._rejected += 1
            self.get_logger().error(f"{names.JTC_JOINT_TRAJECTORY} refused (INVALID_GOAL): "
                                    f"{exc}", throttle_duration_sec=1.0)
        except TrajectoryRejected as exc:
            self._rejected += 1
            self.get_logger().error(f"{names.JTC_JOINT_TRAJECTORY} refused ({exc.code}): {exc}",
                                    throttle_duration_sec=1.0)
        except Exception as exc:  # a message must never kill the node
            self._rejected += 1
            self.get_logger().error(f"{names.JTC_JOINT_TRAJECTORY} failed: {exc!r}")

    async def _sleep(self, seconds: float) -> None:
        await node_sleep(self, seconds)

    async def _execute(self, goal_handle) -> FollowJointTrajectory.Result:
        """FollowJointTrajectory: validate, run, report as the controller's update() does."""
        result = FollowJointTrajectory.Result()
        request = goal_handle.request
        try:
            if len(request.multi_dof_trajectory.points) or \
                    len(request.multi_dof_trajectory.joint_names):
                raise TrajectoryRejected(INVALID_GOAL, "multi_dof_trajectory is not supported "
                                         "(the KR 6-2 has revolute joints only)")
            if request.component_path_tolerance or request.component_goal_tolerance:
                raise TrajectoryRejected(INVALID_GOAL, "component tolerances are not supported")
            tolerances = goal_tolerances(
                self._controller.tolerances, self._joint_names,
                [(t.name, t.position, t.velocity, t.acceleration) for t in request.path_tolerance],
                [(t.name, t.position, t.velocity, t.acceleration) for t in request.goal_tolerance],
                duration_to_seconds(request.goal_time_tolerance))
            goal = Goal(tolerances)
            with self._lock:
                self._follow(self._validate(trajectory_fields(request.trajectory)), goal,
                             PREEMPTED_BY_GOAL)
        except TrajectoryRejected as exc:
            self._rejected += 1
            self.get_logger().error(f"goal refused ({exc.code}): {exc}")
            result.error_code, result.error_string = RESULT_CODES[exc.code], str(exc)
            goal_handle.abort()
            return result
        feedback = FollowJointTrajectory.Feedback(joint_names=self._joint_names)
        while goal.outcome is None:
            await self._sleep(self._monitor_period)
            if goal_handle.is_cancel_requested and goal.outcome is None:
                with self._lock:
                    if self._controller.has_goal(goal):
                        self._controller.cancel()
                    goal.outcome = goal.outcome or ("CANCELED", "")
                break
            with self._lock:
                self._fill_point_triplet(feedback.desired, feedback.actual, feedback.error)
            feedback.header.stamp = seconds_to_time(self._ros_t0 + self._sim_now())
            goal_handle.publish_feedback(feedback)
        code, message = goal.outcome
        if code == "CANCELED":
            goal_handle.canceled()
            return result
        result.error_code, result.error_string = RESULT_CODES[code], message
        if code == SUCCESSFUL:
            goal_handle.succeed()
        else:
            self.get_logger().warning(f"goal aborted ({code}): {message}")
            goal_handle.abort()
        return result

    def _fill_point_triplet(self, desired, actual, error) -> None:
        """Reference, measured state and their difference (lock held)."""
        ref = self._controller.reference
        fill_trajectory_point(desired, ref.q, ref.v, ref.a)
        fill_trajectory_point(actual, self._q, self._v)
        fill_trajectory_point(error, ref.q - self._q, ref.v - self._v)

    def _on_query_state(self, req: QueryTrajectoryState.Request,
                        res: QueryTrajectoryState.Response) -> QueryTrajectoryState.Response:
        """``query_state`` (ros2_controllers' ``query_state_service``): the reference of
        the running trajectory at ``req.time`` (ROS time), every joint in the
        controller's order; why not in ``message`` (upstream only logs it)."""
        res.name = self._joint_names
        if not self._controllers.active(cm.JTC_NAME):
            res.success, res.message = False, "Can't sample trajectory. Controller is not active."
            self.get_logger().error(f"{names.JTC_QUERY_STATE}: {res.message}",
                                    throttle_duration_sec=1.0)
            return res
        try:
            t = time_to_seconds(req.time) - self._ros_t0
            with self._lock:
                answer = self._controller.query(t, self._physics.q, self._physics.v)
        except Exception as exc:  # noqa: BLE001 -- a request must never kill the node
            res.success, res.message = False, f"internal error: {exc!r}"
            self.get_logger().error(f"{names.JTC_QUERY_STATE}: {res.message}")
            return res
        res.success, res.message = answer.success, answer.message
        res.position = answer.q.tolist()
        res.velocity = answer.v.tolist()
        res.acceleration = [] if answer.a is None else answer.a.tolist()
        if not answer.success:
            self.get_logger().error(f"{names.JTC_QUERY_STATE}: {answer.message}",
                                    throttle_duration_sec=1.0)
        return res

    # --- controller_manager (executor thread) ----------------------------------------------
    def _create_controller_manager_services(self) -> None:
        """ros2_control's controller_manager services (:mod:`kr6_dynamics.controller_manager`)."""
        for srv_type, name, callback in (
                (ListControllers, names.CM_LIST_CONTROLLERS, self._on_list_controllers),
                (ListControllerTypes, names.CM_LIST_CONTROLLER_TYPES,
                 self._on_list_controller_types),
                (ListHardwareComponents, names.CM_LIST_HARDWARE_COMPONENTS,
                 self._on_list_hardware_components),
                (ListHardwareInterfaces, names.CM_LIST_HARDWARE_INTERFACES,
                 self._on_list_hardware_interfaces),
                (SwitchController, names.CM_SWITCH_CONTROLLER, self._on_switch_controller),
                (LoadController, names.CM_LOAD_CONTROLLER, None),
                (UnloadController, names.CM_UNLOAD_CONTROLLER, None),
                (ConfigureController, names.CM_CONFIGURE_CONTROLLER, None),
                (CleanupController, names.CM_CLEANUP_CONTROLLER, None),
                (ReloadControllerLibraries, names.CM_RELOAD_CONTROLLER_LIBRARIES, None),
                (SetHardwareComponentState, names.CM_SET_HARDWARE_COMPONENT_STATE, None)):
            if callback is None:
                callback = functools.partial(self._refuse, name.rsplit("/", 1)[-1])
            self.create_service(srv_type, name, callback, qos_profile=qos.SERVICES)

    def _on_goal(self, _goal) -> GoalResponse:
        """Goals are accepted (a bad one is aborted with its reason) while the
        joint_trajectory_controller is active; rejected, as upstream, while it is not."""
        if self._controllers.active(cm.JTC_NAME):
            return GoalResponse.ACCEPT
        self.get_logger().error("Can't accept new action goals. Controller is not running.")
        return GoalResponse.REJECT

    def _on_list_controllers(self, _req, res: ListControllers.Response
                             ) -> ListControllers.Response:
        res.controller = [ControllerState(
            name=c.name, state=c.state, type=c.type, is_async=False,
            update_rate=self._controllers.update_rate,
            claimed_interfaces=list(c.claimed_interfaces),
            required_command_interfaces=list(c.required_command_interfaces),
            required_state_interfaces=list(c.required_state_interfaces))
            for c in self._controllers.controllers.values()]
        return res

    def _on_list_controller_types(self, _req, res: ListControllerTypes.Response
                                  ) -> ListControllerTypes.Response:
        res.types = [c.type for c in self._controllers.controllers.values()]
        res.base_classes = [cm.CONTROLLER_BASE_CLASS] * len(res.types)
        return res

    def _hardware_interface_msgs(self) -> tuple[list, list]:
        return tuple([HardwareInterfaceMsg(name=i.name, data_type=i.data_type,
                                           is_available=i.is_available, is_claimed=i.is_claimed)
                      for i in group] for group in self._controllers.hardware_interfaces())

    def _on_list_hardware_components(self, _req, res: ListHardwareComponents.Response
                                     ) -> ListHardwareComponents.Response:
        command, state = self._hardware_interface_msgs()
        res.component = [HardwareComponentState(
            name=cm.HARDWARE_NAME, type=cm.HARDWARE_TYPE, is_async=False,
            rw_rate=self._controllers.update_rate, plugin_name=cm.HARDWARE_PLUGIN,
            state=LifecycleState(id=LifecycleState.PRIMARY_STATE_ACTIVE, label="active"),
            command_interfaces=command, state_interfaces=state)]
        return res

    def _on_list_hardware_interfaces(self, _req, res: ListHardwareInterfaces.Response
                                     ) -> ListHardwareInterfaces.Response:
        res.command_interfaces, res.state_interfaces = self._hardware_interface_msgs()
        return res

    def _on_switch_controller(self, req: SwitchController.Request,
                              res: SwitchController.Response) -> SwitchController.Response:
        """Deactivating the joint_trajectory_controller aborts its goal (INVALID_GOAL, as
        upstream's on_deactivate) and brings the robot to rest (jerk-limited, kr6's stop);
        while inactive it takes no trajectory. Deactivating the joint_state_broadcaster
        stops /joint_states."""
        with self._lock:
            result = self._controllers.switch(list(req.activate_controllers),
                                              list(req.deactivate_controllers), req.strictness)
            if cm.JTC_NAME in result.deactivated:
                self._end_goal(self._controller.cancel(), INVALID_GOAL,
                               "Current goal cancelled during deactivate transition.")
        log = self.get_logger()
        if result.activated or result.deactivated:
            log.info(f"controllers activated: {list(result.activated)}, deactivated: "
                     f"{list(result.deactivated)}")
        if not result.ok:
            log.error(f"{names.CM_SWITCH_CONTROLLER}: {result.message.strip()}")
        res.ok, res.message = result.ok, result.message
        return res

    def _refuse(self, service: str, req, res):
        """load / unload / configure / cleanup_controller, reload_controller_libraries,
        set_hardware_component_state: ok false (the controllers are built in)."""
        self.get_logger().error(cm.refusal(service, getattr(req, "name", "")))
        res.ok = False
        if isinstance(res, SetHardwareComponentState.Response):
            res.state = LifecycleState(id=LifecycleState.PRIMARY_STATE_ACTIVE, label="active")
        return res

    def _lockstep_advance(self) -> None:
        if self._clock_mode == "lockstep":
            self._physics_steps(self._lockstep_steps)
            self._publish_state()

    def _on_step(self, req: StepSimulation.Request,
                 res: StepSimulation.Response) -> StepSimulation.Response:
        """/kr6/sim/step: ``req.steps`` physics steps (lockstep only); /joint_states at
        every publish period on the way, as the running clocks publish."""
        if self._clock_mode != "lockstep":
            res.success = False
            res.message = f"step needs clock lockstep (this sim runs {self._clock_mode})"
        elif not 1 <= req.steps <= MAX_STEPS_PER_REQUEST:
            res.success = False
            res.message = f"steps {req.steps}: must be 1 .. {MAX_STEPS_PER_REQUEST}"
        else:
            res.success, res.message = True, f"{req.steps} step(s)"
        with self._lock:
            for _ in range(req.steps if res.success else 0):
                self._physics_step()
                if self._timing.steps % self._publish_every == 0:
                    self._publish_state()
            res.total_steps = self._timing.steps
            res.sim_time = self._physics.t
        return res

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
        """Position mode, holding q; a running goal is aborted (lock held)."""
        self._mode = "position"
        self._end_goal(self._controller.hold(q), INVALID_GOAL, "aborted: the robot was set "
                       "to hold (reset, set_state, watchdog or a diverged simulation)")
        self._watchdog.tripped = True

    # --- physics (physics thread, or executor thread in lockstep) ------------------------
    def _physics_step(self) -> None:
        """One physics step of dt (caller holds the lock): the servo, then the physics.

        The hot path of the node: computed torque toward the controller's reference
        (``PhysicsStepper.servo_steps``, in C with the physics), or in torque mode the
        commanded effort (``step_unchecked``: the arrays are the node's own, commands
        were checked on arrival).
        """
        physics = self._physics
        try:
            if self._mode == "torque":
                if self._watchdog_on and self._watchdog.check(physics.t):
                    self._enter_hold(physics.q)
                    self._hold(1)
                else:
                    physics.step_unchecked(self._effort_cmd)
            elif self._controller.active:
                ref = self._controller.reference_at(physics.t, self._state)
                physics.servo_steps(1, ref.qv, ref.a, ref.tau_ff, self._pd_gains)
            else:
                self._hold(1)
        except SimulationDivergedError as exc:
            self._diverged(exc)
        self._timing.steps += 1

    def _physics_steps(self, count: int) -> None:
        """``count`` physics steps (lock held); holding, all in one call of the kernel;
        following a trajectory, the steps that need no Python in the kernel
        (:meth:`TrajectoryController.native_steps`), the others one by one."""
        if self._mode == "torque" or self._controller.active:
            while count > 0:
                if self._mode != "torque" and self._controller.active:
                    done = self._controller.native_steps(self._physics, count,
                                                         self._pd_gains)
                    self._timing.steps += done
                    count -= done
                    if count == 0:
                        return
                self._physics_step()
                count -= 1
            return
        try:
            self._hold(count)
        except SimulationDivergedError as exc:
            self._diverged(exc)
        self._timing.steps += count

    def _hold(self, count: int) -> None:
        """``count`` servo steps toward the hold reference (q, zero v, no feed-forward)."""
        self._physics.servo_steps(count, self._controller.reference.qv, None, None,
                                  self._pd_gains)

    def _diverged(self, exc: SimulationDivergedError) -> None:
        self.get_logger().error(f"{exc}; holding", throttle_duration_sec=1.0)
        self._enter_hold(self._physics.q)

    def _pack_state(self) -> float:
        """Write the current /joint_states into the node's CDR template ``_js_cdr``; its
        stamp in ROS seconds (lock held).

        One call of the kernel fills the node's JointState template (names fixed; stamp,
        positions, velocities, efforts written in place: ``pack_state``).
        """
        seconds = self._ros_t0 + self._physics.t
        pack_state(self._js_cdr, self._js_offsets, seconds, self._state,
                   self._physics.effort_view)
        return seconds

    def _state_cdr(self) -> tuple[bytes, float]:
        """(the current /joint_states as CDR bytes, its stamp in ROS seconds) (lock held)."""
        seconds = self._pack_state()
        return bytes(self._js_cdr), seconds

    def _publish_state(self) -> None:
        """/joint_states (and /clock) now, as CDR bytes (lock held)."""
        seconds = self._pack_state()
        if self._controllers.active(cm.JSB_NAME):
            self._js_pub.publish(bytes(self._js_cdr))
        self._published_state(seconds)

    def _published_state(self, seconds: float) -> None:
        """After a /joint_states of stamp ``seconds`` (ROS s): /clock, and every
        ``state_every``-th time the controller state, if anybody listens (from this
        thread: a timer of the executor would cost more than the message) (lock held)."""
        self._tick_clock(seconds)
        self._published += 1
        if self._published % self._state_every == 0 and \
                self._controllers.active(cm.JTC_NAME) and \
                self._jtc_state_pub.get_subscription_count() > 0:
            self._publish_controller_state(seconds_to_time(seconds))

    def _publish_burst(self) -> None:
        """Publish the staged messages of the burst, in order, and empty it."""
        for data, seconds in self._burst:
            if self._controllers.active(cm.JSB_NAME):
                self._js_pub.publish(data)
            self._tick_clock(seconds)
        self._burst.clear()

    def _tick_clock(self, seconds: float) -> None:
        """/clock (publish_clock) with every ``clock_every``-th /joint_states (its stamp,
        ROS seconds)."""
        if self._clock_pub is None:
            return
        self._clock_count += 1
        if self._clock_count >= self._clock_every:
            self._clock_count = 0
            self._clock_msg.clock = seconds_to_time(seconds)
            self._clock_pub.publish(self._clock_msg)

    def _run(self) -> None:
        timing = self._timing
        timing.started_wall = time.monotonic()
        self._pacing = Pacing(timing.started_wall, timing.steps, self._pacing.step_wall)
        with self._lock:
            self._ros_t0 = self._ros_time_origin()
        try:
            if self._clock_mode == "fast":
                self._run_fast()
            else:
                self._run_realtime()
        except (_rclpy.RCLError, InvalidHandle):
            if self.context.ok():
                raise
            # SIGINT/SIGTERM: rclpy shut the context down while a step published, before
            # destroy_node stopped this loop; the node is going away, the loop ends quietly.

    def _run_fast(self) -> None:
        """As fast as possible: one lock per publish period, messages sent in bursts,
        the commands that arrived taken after each burst (:meth:`_take_commands`)."""
        while self._running:
            with self._lock:
                self._physics_steps(self._publish_every)
                self._burst.append(self._state_cdr())
            if len(self._burst) == FAST_PUBLISH_BURST:
                self._publish_burst()
                self._take_commands()
        self._publish_burst()

    def _take_commands(self) -> None:
        """The trajectories and effort commands that arrived, applied now (physics
        thread, lock not held): on the realtime clock at each wake-up, before its steps
        (as ros2_controllers' update() reads the topic's realtime buffer: a command
        takes effect at the next update, here at most ``wake_period`` after it came);
        on the fast clock between two bursts (at most ``FAST_PUBLISH_BURST`` publish
        periods of simulated time after they arrived).

        Not left to the executor. In fast mode it shares the GIL with this flat-out
        loop: now and then it ran the callback hundreds of ms of wall time after DDS had
        delivered and acknowledged the message (seconds of simulated time: in
        test_sim_time the robot missed motion_server's windows and left the path by up
        to 735 mm); taken here, the simulation waits for them instead. In realtime an
        executor wake-up per command, with its wait set of every service of the node
        rebuilt in Python, cost more than taking the command (py-spy of the milling
        program: the executor's wait 30 % of sim_robot's GIL time, its callbacks' work
        14 %; ``./kr6 bench motion``).
        """
        for data in take_waiting(self._trajectory_sub):
            self._on_trajectory(data)
        for data in take_waiting(self._effort_sub):
            self._on_effort(deserialize_message(data, Float64MultiArray))

    def _run_realtime(self) -> None:
        """Paced by absolute wall time: one wake-up per ``wake_period`` runs its steps.

        The steps run once the wall clock has reached the end of the last of them, so
        the simulation never runs ahead of real time; each publish period's
        /joint_states leaves right after its steps, with its own stamp. After a host
        stall the missed steps run back to back (never skipped) and the stall is counted.
        The loop runs in C (:meth:`_run_paced`); the wake-up after a command came,
        which takes it, and any wake-up of several publish periods or without the
        joint_state_broadcaster is :meth:`_realtime_wake`.
        """
        self._k = 0
        python_next = False
        wait_set = _rclpy.WaitSet(2, 0, 0, 0, 0, 0, self.context.handle)
        with wait_set:
            while self._running:
                if not python_next and self._paces_natively():
                    python_next = self._run_paced(wait_set)
                else:
                    self._realtime_wake()
                    python_next = False

    def _realtime_wake(self) -> None:
        """One wake-up of the realtime loop: wait until it is due, take the commands,
        run its steps and publish each publish period's /joint_states."""
        every = self._publish_every
        target = self._pacing.due(self._k + every * self._publishes_per_wake)
        lag = time.monotonic() - target
        if lag < 0:
            time.sleep(-lag)
        self._record_lag(lag)
        self._take_commands()
        for _ in range(self._publishes_per_wake):
            with self._lock:
                self._physics_steps(every)
                self._k += every
                self._publish_state()
        if lag > OVERRUN_S:
            time.sleep(0)

    def _record_lag(self, lag: float) -> None:
        if self._timing.record(lag):
            self.get_logger().warning(
                f"host stall: {lag * 1e3:.1f} ms behind, catching up "
                f"(stall {self._timing.stalls})", throttle_duration_sec=5.0)

    def _paces_natively(self) -> bool:
        """True while each wake-up is one /joint_states from the joint_state_broadcaster:
        the wake-ups :meth:`_run_paced` runs (one publish period per wake-up, the
        broadcaster active)."""
        return self._publishes_per_wake == 1 and self._controllers.active(cm.JSB_NAME)

    def _run_paced(self, wait_set) -> bool:
        """The realtime loop in C (``_rcl_io.paced_run``: the wait until each wake-up, the
        check for commands and the /joint_states publish, GIL released), with
        :meth:`_paced_tick` for each wake-up's steps. Returns at the first command (True:
        the next wake-up is Python's, which takes it) or when the tick declines (False).

        Why: the Python wake-up (sleep, two takes of the command topics, steps, publish
        through rclpy) was most of sim_robot's CPU, idle and running the milling program
        (``./kr6 bench motion``: idle with the client reading /tf was over its 8 %).
        """
        pacing = self._pacing
        subscriptions = (self._trajectory_sub.handle, self._effort_sub.handle)
        try:
            with subscriptions[0], subscriptions[1], self._js_pub.handle:
                status, self._k = paced_run(
                    wait_set.pointer, [h.pointer for h in subscriptions],
                    self._js_pub.handle.pointer, self._js_cdr,
                    functools.partial(self._paced_tick, pacing), pacing.wall0, pacing.step0,
                    pacing.step_wall, self._k, self._publish_every)
        except RuntimeError:            # an rcl error: rclpy shut the context down?
            if self.context.ok():
                raise
            self._running = False       # the node is going away: the loop ends quietly
            return False
        return status == RUN_DATA

    def _paced_tick(self, pacing: Pacing, lag: float) -> bool:
        """One wake-up of :meth:`_run_paced`, ``lag`` s late: False (nothing done) if it
        is no longer one for the C or the pacing changed; else its steps, and the
        /joint_states written into ``_js_cdr`` for the C to publish: True."""
        with self._lock:
            if not (self._running and self._pacing is pacing and self._paces_natively()):
                return False
            self._record_lag(lag)
            self._physics_steps(self._publish_every)
            self._published_state(self._pack_state())
            return True

    def real_time_factor(self) -> float:
        wall = time.monotonic() - self._timing.started_wall
        return self._timing.steps * self._dt / wall if wall > 0 else 0.0

    def _publish_controller_state(self, stamp: Time) -> None:
        """joint_trajectory_controller/controller_state (lock held)."""
        msg = self._state_msg
        self._fill_point_triplet(msg.reference, msg.feedback, msg.error)
        msg.header.stamp = stamp
        msg.output = msg.reference
        self._jtc_state_pub.publish(msg)

    def _publish_status(self) -> None:
        timing = self._timing
        lags = np.array(timing.lags[-10_000:]) if timing.lags else np.zeros(1)
        controller = self._controller
        mode = self._mode if self._mode == "torque" or controller.active else "hold"
        values = {
            "clock": self._clock_mode, "mode": mode,
            "sim_time": f"{self._physics.t:.6f}", "steps": str(timing.steps),
            "wall_time": f"{time.monotonic() - timing.started_wall:.6f}",
            "real_time_factor": f"{self.real_time_factor():.6f}",
            "target_real_time_factor": (f"{self._dt / self._pacing.step_wall:.6f}"
                                        if self._clock_mode == "realtime" else "-"),
            "overruns": str(timing.overruns), "stalls": str(timing.stalls),
            "worst_lag_ms": f"{timing.worst_lag * 1e3:.3f}",
            "p99_lag_ms": f"{np.percentile(lags, 99) * 1e3:.3f}",
            "clamped_reference_steps": str(controller.clamped_steps),
            "trajectories_ran_out": str(controller.ran_out),
            "refused_trajectories": str(self._rejected),
            "joint_states_subscribers": str(self._js_pub.get_subscription_count()),
            **{name: c.state for name, c in self._controllers.controllers.items()},
        }
        status = DiagnosticStatus(name="sim_robot", hardware_id="kr6_2",
                                  level=DiagnosticStatus.OK, message=mode,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(array)

    def destroy_node(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(SimRobot, args)


if __name__ == "__main__":
    main()
