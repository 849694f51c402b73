"""Node ``motion_server``: /kr6/execute_motion (ExecuteMotion) and /kr6/goal_pose.

Plans with :class:`kr6_kinematics.motion.MotionPlanner` (ruckig-timed) and streams the
plan to the joint_trajectory_controller of ``sim_robot`` (or of any robot driver) on its
topic ``joint_trajectory_controller/joint_trajectory``: every ``window_period`` a
JointTrajectory with the plan's samples (positions, velocities, accelerations: quintic
interpolation in the controller) from now to ``window_period + window_lead`` ahead,
header stamp = the time of its first sample, then a braking tail along the plan's path
(:mod:`kr6_kinematics.plan_stream`). Each window replaces the rest of the running
trajectory where it starts, so a host stall of this node up to ``window_lead`` never
starves the robot, and the controller -- one interpolator, in the physics loop --
follows the plan at its stamps; a longer stall runs the robot into the tail, which
slows it down on the path, and the next window resumes from there. The planned
trajectory is published on
``/kr6/planned_trajectory``.

* An action goal is planned completely before anything moves; an invalid or
  unreachable goal, or one whose path collides with the robot itself (Pinocchio/coal,
  :mod:`kr6_kinematics.collision`), ends at once with INVALID_GOAL / NO_IK_SOLUTION /
  JOINT_LIMITS_VIOLATED and a message. While a goal runs, further goals are rejected.
  Cancel decelerates to a stop within the limits. The result carries the execution
  time and the maximum deviation of the *simulated* tool0 (FK of ``/joint_states``,
  matched to the plan by stamp) from the programmed path.
* A pose on ``/kr6/goal_pose`` (PoseStamped of tool0 in base_link: in a namespace
  ``robot1/base_link``, parameter ``frame_prefix``) is a PTP there; it
  preempts whatever runs, smoothly: the new plan starts on a sample of the running one,
  ``start_lead`` ahead, from its state there (a running action goal is aborted with a
  message saying so); its first window goes out from the callback.

One single-threaded executor serves everything and no thread of its own: the action's
execute callback is a coroutine that plans, then awaits the end of its motion; windows
leave from a timer that runs only while a plan does, and for an action goal the same
timer callback handles its cancel and publishes its feedback (one executor round per
window period, not two and a timer created and destroyed per period: each round runs
the executor's Python with cold caches, ``./kr6 bench motion``). /joint_states
is taken raw (bytes, decoded only for a start state and, as they are taken, folded into
the running goal's deviation maxima) by polling, not by the executor: a subscription of the NotForTheExecutor group,
drained when a plan starts and every window period while one runs, so that holding
still costs next to nothing (an rclpy executor wake-up per message would cost about 10 %
of a core at 250 Hz). On the wall clock the subscription exists only while states are
needed: a goal or goal pose subscribes (its first state comes within a few ms, polled
every ``STATE_POLL_S``), the subscription is dropped ``joint_states_keep`` after the
last motion ended, so that an idle robot's 250 deliveries a second cost neither side
anything (``./kr6 bench motion``). On simulated time it stays (a lock-step sim publishes
only when stepped: a subscription made after the step would wait for the next one).

Time is the node's ROS time (``use_sim_time``: sim_robot's simulated ``/clock``):
windows, stamps, feedback, the settling wait, a state's age and the result's
duration; only the bounded waits for start-up (``STATE_WAIT_S``) run on the wall clock.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from kr6_description.poses import scipy_rotation
from kr6_description.ros.node_main import node_sleep, run_node, steady_clock
from kr6_description.ros.service_thread import NotForTheExecutor, take_waiting
from kr6_description.ros import names, qos
from kr6_description.ros.frames import declare_frame_prefix
from kr6_description.ros.conversions import (MessageConversionError, matrix_from_pose,
                                             path_cdr, time_to_seconds, trajectory_cdr)
from kr6_description.ros.memory import IdleRelease
from kr6_description.robot_state import joint_state_batch
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import ErrorCodes
from kr6_kinematics.collision import SelfCollisionChecker
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import (MotionPlan, MotionPlanner, MotionPlanningError,
                                   MotionSegment)
from kr6_kinematics.motion_msgs import segment_from_msg
from kr6_kinematics.motion_types import deviation_from_paths
from kr6_kinematics.plan_stream import PlanStream

ERROR_CODE_VALUES = {"INVALID_GOAL": ErrorCodes.INVALID_GOAL,
                     "NO_IK_SOLUTION": ErrorCodes.NO_IK_SOLUTION,
                     "JOINT_LIMITS_VIOLATED": ErrorCodes.JOINT_LIMITS_VIOLATED}
#: After the end of a plan, wait this long for the robot to settle before measuring.
SETTLE_S = 0.3
#: Joint states older than this are not a valid start state for planning (s).
STATE_MAX_AGE_S = 0.5
#: A goal succeeds only if every joint stands this close (rad) to the plan's end
#: SETTLE_S after it: the deviation from the path cannot tell a robot that never moved
#: (a controller that ignores the stream) from one that followed, as it stands on the
#: path's first point.
ARRIVAL_TOLERANCE_RAD = 2e-3
#: How long a goal waits for the first joint states after start-up (s; a sim_robot
#: started beside this node takes several seconds to come up on a loaded host).
STATE_WAIT_S = 15.0
#: While a goal waits for its first joint states they are polled this often (wall s),
#: for STATE_QUICK_POLL_S (a fresh subscription matches in a few ms), then every 20 ms.
STATE_POLL_S = 0.002
STATE_QUICK_POLL_S = 0.1
#: /joint_states are unsubscribed this long (wall s) after the last motion ended (wall
#: clock only; checked every DROPPED_POLL_S; parameter ``joint_states_keep``).
STATES_KEEP_S = 10.0
#: A new plan starts this far ahead (s; parameter ``start_lead``), on a sample of the
#: running one: its first window reaches the controller before it starts, which then
#: switches exactly there.
START_LEAD_S = 0.02
#: /kr6/planned_trajectory carries at most this many samples (100 s at 250 Hz, 4.4 MB
#: latched); a longer plan is sent every k-th sample (bench/bench_memory.py).
MAX_PLAN_POINTS = 25_000
#: A plan's path is checked for self-collision at every sample up to this many (about
#: 8 us each), at evenly spread samples beyond (``bench/bench_collision.py``).
MAX_COLLISION_CHECKS = 20_000
#: /kr6/planned_tool_path carries at most this many poses (a viewer's line).
MAX_PATH_POSES = 2_000
#: An ended goal's request and result are kept this long for late result requests
#: (rclpy's default of 900 s keeps a 5,000-segment request, 7 MB, for 15 minutes).
RESULT_TIMEOUT_S = 10.0
#: A pending memory release (``kr6_description.ros.memory.IdleRelease``) is polled this
#: often (wall s): an ended goal is dropped by the action server about RESULT_TIMEOUT_S
#: after its end, its memory given back then (DROPPED_WAIT_S at the latest), and nothing
#: is released while a motion streams.
DROPPED_POLL_S = 1.0
DROPPED_WAIT_S = RESULT_TIMEOUT_S + 30.0
#: A measured start state up to this far outside a joint limit (rad, the end stops'
#: band: 0.5 deg) is planned from the limit (the controller brings the robot back).
START_LIMIT_BAND = math.radians(0.5)


@dataclass
class Active:
    """A plan being streamed: ``t0`` the ROS time (s) of its time 0, ``stream`` its
    windows (and the time map after stalls). An ExecuteMotion goal's plan carries its
    ``goal_handle`` and ``finished``, the Future its execute callback awaits: done with
    the last Active of the goal (its stop, after a cancel) once that is no longer
    streamed (ended or preempted)."""

    plan: MotionPlan
    t0: float
    owner: str
    stream: PlanStream
    outcome: str = ""
    stopping: bool = False
    sent_all: bool = False
    deviation: Deviation | None = None
    goal_handle: object | None = None
    finished: Future | None = None


@dataclass
class Deviation:
    """Running maxima (m) of the simulated tool0's deviation from a plan's paths.

    /joint_states are folded in as they are taken (each matched to the plan sample at
    its stamp), so a long program keeps three numbers, not its every state.
    """

    plan: MotionPlan
    stream: PlanStream
    overall: float = 0.0
    on_path: float = 0.0
    blend_excess: float = -math.inf
    states: int = 0

    def add(self, data: list[bytes]) -> None:
        """Fold in CDR /joint_states (read in place: :func:`joint_state_batch`)."""
        plan = self.plan
        stamps, positions = joint_state_batch(data)
        keep = np.flatnonzero((stamps >= self.stream.t0) & (stamps <= self.stream.last.tau[-1]))
        # Map the stamps before forgetting: a batch may span more than the second kept
        # (simulated time in fast mode runs seconds between two takes).
        t = self.stream.plan_time(stamps)
        self.stream.forget_before(float(stamps.max()) - 1.0)
        if len(keep) == 0:
            return
        q = np.array([positions[i] for i in keep])
        match = np.clip(np.rint(t[keep] / plan.dt).astype(int), 0, len(plan.t) - 1)
        segment = plan.segment_index[match]
        d = deviation_from_paths(plan.kinematics, plan.paths, segment, plan.blend[match], q)
        in_blend = plan.blend[match]
        radius = np.array([plan.segments[i].blend_radius for i in segment])
        self.states += len(keep)
        for name, values in (("overall", d), ("on_path", d[~in_blend]),
                             ("blend_excess", d[in_blend] - radius[in_blend])):
            finite = values[np.isfinite(values)]
            if finite.size:
                setattr(self, name, max(getattr(self, name), float(finite.max())))

    def result(self) -> tuple[float, float, float]:
        """(overall max, max outside blends, max excess over the blend radius); zeros
        where no Cartesian path is programmed."""
        excess = self.blend_excess if math.isfinite(self.blend_excess) else 0.0
        return self.overall, self.on_path, excess


def _finish(active: Active) -> None:
    """Tell the execute callback waiting on ``active`` (if any) that it is no longer
    streamed."""
    if active.finished is not None and not active.finished.done():
        active.finished.set_result(active)


class MotionServer(Node):
    """Declares parameters, creates endpoints; windows of the plan leave from a timer."""

    def __init__(self) -> None:
        super().__init__("motion_server")
        tool = self.declare_parameter("tool", "", ParameterDescriptor(
            description="Default tool whose TCP (tool0) goal poses and segments without a "
                        "tool command; empty = the parameter file's default",
                        read_only=True)).value
        rate = self.declare_parameter("sample_rate", 250.0, ParameterDescriptor(
            description="Plan samples per second sent to the controller (Hz)",
            read_only=True, floating_point_range=[
                FloatingPointRange(from_value=10.0, to_value=2000.0)])).value
        self._period = self.declare_parameter("window_period", 0.1, ParameterDescriptor(
            description="A window of the plan is sent every this long (s)", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0)])).value
        self._lead = self.declare_parameter("window_lead", 0.15, ParameterDescriptor(
            description="Each window reaches this far beyond the next one (s): a host stall "
                        "of this node shorter than that never starves the robot (on "
                        "simulated time faster than the wall clock the stall counts "
                        "that many times: ./kr6 up --sim-time sets 4 s)",
            read_only=True, floating_point_range=[
                FloatingPointRange(from_value=0.02, to_value=60.0)])).value
        self._start_lead = self.declare_parameter(
            "start_lead", START_LEAD_S, ParameterDescriptor(
                description="A plan starts this long after it is ready, or after now on the "
                            "running one (s): its first window reaches the controller "
                            "first (simulated time faster than the wall clock needs "
                            "longer: ./kr6 up --sim-time sets 5 s)",
                read_only=True, floating_point_range=[
                    FloatingPointRange(from_value=0.001, to_value=10.0)])).value
        self._states_keep = self.declare_parameter(
            "joint_states_keep", STATES_KEEP_S, ParameterDescriptor(
                description="On the wall clock /joint_states are subscribed from a goal on "
                            "and unsubscribed this long after the last motion ended (s)",
                read_only=True, floating_point_range=[
                    FloatingPointRange(from_value=0.0, to_value=3600.0)])).value
        self._kin = Kinematics(tool=tool or None)
        scipy_rotation()  # LIN/CIRC orientations: loaded now, not in the first plan
        self._base_frame = declare_frame_prefix(self) + self._kin.model.base_frame
        self._planner = MotionPlanner(self._kin, dt=1.0 / rate)
        self._planners = {self._kin.tool.name: self._planner}
        # The default tool's self-collision model is built now (0.1-0.4 s), not by the
        # first goal; other tools' when a program first uses them.
        self._checkers: dict[str, SelfCollisionChecker] = {
            self._kin.tool.name: self._kin.collision_checker}
        self._joint_names = list(self._kin.model.joint_names)
        self._active: Active | None = None
        self._latest: tuple[float, bytes] | None = None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._newest_stamp = 0.0
        self._pending_pose: tuple[float, np.ndarray] | None = None
        self._goals_running = 0
        self._goals_accepted = 0          # accepted by _on_goal, not yet ended
        self._trajectory_pub = self.create_publisher(JointTrajectory,
                                                     names.JTC_JOINT_TRAJECTORY, qos.COMMAND)
        self._plan_pub = self.create_publisher(JointTrajectory, names.PLANNED_TRAJECTORY,
                                               qos.LATCHED)
        self._path_pub = self.create_publisher(Path, names.PLANNED_TOOL_PATH, qos.LATCHED)
        self._states_sub = None
        self._states_used = time.monotonic()
        self._lazy_states = not self._sim_time
        if not self._lazy_states:
            self._subscribe_states()
        self.create_subscription(PoseStamped, names.GOAL_POSE, self._on_goal_pose,
                                 qos.COMMAND)
        self._action = ActionServer(self, ExecuteMotion, names.EXECUTE_MOTION,
                                    execute_callback=self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _h: CancelResponse.ACCEPT,
                                    goal_service_qos_profile=qos.SERVICES,
                                    result_service_qos_profile=qos.SERVICES,
                                    cancel_service_qos_profile=qos.SERVICES,
                                    result_timeout=RESULT_TIMEOUT_S)
        self._timer = self.create_timer(self._period, self._stream)
        self._timer.cancel()
        self._memory = IdleRelease(DROPPED_WAIT_S)
        self._memory_timer = self.create_timer(DROPPED_POLL_S, self._poll_memory,
                                               clock=steady_clock())
        self._memory_timer.cancel()
        self._state_wait_timer = self.create_timer(STATE_POLL_S, self._wait_pending_pose,
                                                   clock=steady_clock())
        self._state_wait_timer.cancel()
        self._states_timer = self.create_timer(DROPPED_POLL_S, self._drop_idle_states,
                                               clock=steady_clock())
        self._states_timer.cancel()
        self.get_logger().info(
            f"windows of {(self._period + self._lead) * 1e3:.0f} ms every "
            f"{self._period * 1e3:.0f} ms to {names.JTC_JOINT_TRAJECTORY}, tool "
            f"'{self._kin.tool.name}'")

    # --- clock and state --------------------------------------------------------------
    def _now(self) -> float:
        """ROS time (s); on simulated time at least the newest /joint_states stamp taken
        (the clock moves only when the executor takes a /clock: after a long callback,
        planning a program say, it is stale by that callback's wall time times the
        simulation's speed)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        return max(now, self._newest_stamp) if self._sim_time else now

    def _subscribe_states(self) -> None:
        """Subscribe to /joint_states if not subscribed (they are needed now)."""
        self._states_used = time.monotonic()
        if self._states_sub is not None:
            return
        self._states_sub = self.create_subscription(
            JointState, names.JOINT_STATES, lambda _data: None, qos.STATE_POLLED, raw=True,
            callback_group=NotForTheExecutor())
        if self._lazy_states:
            self._states_timer.reset()

    def _drop_idle_states(self) -> None:
        """Timer (steady, DROPPED_POLL_S): unsubscribe ``joint_states_keep`` after the
        last use (a running motion, a pending pose or a goal count as using them)."""
        if self._active is not None or self._pending_pose is not None or \
                self._goals_running:
            self._states_used = time.monotonic()
            return
        if time.monotonic() - self._states_used < self._states_keep:
            return
        self._states_timer.cancel()
        if self._states_sub is None:
            return
        self.destroy_subscription(self._states_sub)
        self._states_sub = None
        self._latest = None

    def _take_states(self, into: Deviation | None = None) -> None:
        """Take the /joint_states that arrived (polled: holding still costs nothing).

        They are folded into the running goal's deviation (or into ``into``).
        """
        if self._states_sub is None:
            return
        taken = take_waiting(self._states_sub)
        if not taken:
            return
        if self._sim_time:
            newest = deserialize_message(taken[-1], JointState).header.stamp
            self._newest_stamp = max(self._newest_stamp, time_to_seconds(newest))
        self._latest = (self._now(), taken[-1])
        if into is None and self._active is not None:
            into = self._active.deviation
        if into is not None:
            into.add(taken)

    def _state_is_recent(self) -> bool:
        self._subscribe_states()
        self._take_states()
        return (self._latest is not None
                and self._now() - self._latest[0] <= STATE_MAX_AGE_S)

    def _measured_q(self) -> np.ndarray:
        """The newest /joint_states positions (INVALID_GOAL if none is recent)."""
        if not self._state_is_recent():
            raise MotionPlanningError("INVALID_GOAL",
                                      f"no recent {names.JOINT_STATES}: is sim_robot running?")
        msg = deserialize_message(self._latest[1], JointState)
        if list(msg.name) != self._joint_names or len(msg.position) != 6:
            raise MotionPlanningError("INVALID_GOAL", f"{names.JOINT_STATES} names "
                                      f"{list(msg.name)} are not {self._joint_names}")
        q = np.array(msg.position)
        model = self._kin.model
        outside = np.maximum(model.q_min - q, q - model.q_max)
        if (outside > START_LIMIT_BAND).any():
            i = int(np.argmax(outside))
            raise MotionPlanningError(
                "JOINT_LIMITS_VIOLATED", f"the robot stands {math.degrees(outside[i]):.3f} deg "
                f"outside the limits of {self._joint_names[i]}: reset it (/kr6/sim/reset)")
        return np.clip(q, model.q_min, model.q_max)

    def _start(self) -> tuple[float | None, np.ndarray, np.ndarray, np.ndarray]:
        """(ROS time, q, v, a) a new plan starts from: on the running plan, or at rest.

        At rest the time is None: the plan starts when it is ready (planning a long
        program takes a while), ``start_lead`` after :meth:`_begin`.
        """
        active = self._active
        if active is not None:
            return active.stream.state_at(self._now() + self._start_lead)
        zero = np.zeros(6)
        return None, self._measured_q(), zero, zero

    # --- streaming --------------------------------------------------------------------
    def _begin(self, plan: MotionPlan, t0: float | None, owner: str) -> Active:
        """Make ``plan`` (from ROS time t0) the streamed one; its first window goes now."""
        self._take_states()
        if t0 is None:
            t0 = self._now() + self._start_lead
        if self._active is not None:
            self._active.outcome = self._active.outcome or f"preempted by {owner}"
            _finish(self._active)
        active = Active(plan, t0, owner, PlanStream(plan, t0, self._period, self._lead))
        self._active = active
        if self._timer.is_canceled():
            self._timer.reset()
        self._send_window(active)
        self._publish_plan(active)
        return active

    def _send_window(self, active: Active) -> None:
        """The plan from now to one period plus the lead ahead, then its braking tail."""
        stalls = active.stream.stalls
        w = active.stream.window(self._now())
        self._trajectory_pub.publish(trajectory_cdr(
            self._joint_names, float(w.tau[0]), w.time_from_start, w.q, w.v, w.a))
        active.sent_all = w.reaches_end
        if active.stream.stalls > stalls:
            self.get_logger().warning(
                "stream stalled beyond the window lead: the robot slowed down on the path, "
                "resuming", throttle_duration_sec=1.0)

    def _stream(self) -> None:
        """Timer: the next window of the running plan; a plan is done at its end. For an
        ExecuteMotion goal also its cancel (a jerk-limited stop replaces the plan) and
        its feedback, in this one round of the executor per period."""
        active = self._active
        if active is None:
            self._timer.cancel()
            return
        self._take_states()
        if active.goal_handle is not None and not active.stopping and \
                active.goal_handle.is_cancel_requested:
            active = self._stop_for_cancel(active)
        if not active.sent_all:
            self._send_window(active)
        if active.goal_handle is not None:
            self._publish_feedback(active)
        if active.stream.done(self._now()):
            self._active = None
            _finish(active)
            if active.deviation is None:
                self._release_memory()

    def _stop_for_cancel(self, active: Active) -> Active:
        """A canceled goal: its plan replaced by a jerk-limited stop from the state the
        robot is commanded to now (the goal's handle and Future carried over)."""
        t0, q, v, a = self._start()
        t0 = t0 or self._now() + self._start_lead
        plan = self._planner.plan_stop(q, v, a)
        stop = Active(plan, t0, active.owner, PlanStream(plan, t0, self._period, self._lead),
                      stopping=True, goal_handle=active.goal_handle, finished=active.finished)
        self._active = stop
        self._send_window(stop)
        return stop

    def _publish_feedback(self, active: Active) -> None:
        """ExecuteMotion feedback: the segment, progress and setpoint of the plan now."""
        progress = active.stream.progress(self._now())
        t = progress * active.plan.duration
        k = int(np.clip(round(t / active.plan.dt), 0, len(active.plan.t) - 1))
        q, v, _ = active.plan.evaluate(t)
        feedback = ExecuteMotion.Feedback()
        feedback.segment_index = int(active.plan.segment_index[k])
        feedback.progress = progress
        feedback.setpoint = JointState(name=self._joint_names, position=q.tolist(),
                                       velocity=v.tolist())
        active.goal_handle.publish_feedback(feedback)

    def _publish_plan(self, active: Active) -> None:
        """The planned trajectory on /kr6/planned_trajectory, its tool0 path on
        /kr6/planned_tool_path (base_link)."""
        plan = active.plan
        k = np.unique(np.r_[0:len(plan.t):math.ceil(len(plan.t) / MAX_PATH_POSES),
                            len(plan.t) - 1])
        self._path_pub.publish(path_cdr(self._base_frame, active.t0,
                                        plan.kinematics.forward_kinematics_batch(plan.q[k])))
        k = np.unique(np.r_[0:len(plan.t):math.ceil(len(plan.t) / MAX_PLAN_POINTS),
                            len(plan.t) - 1])
        self._plan_pub.publish(trajectory_cdr(self._joint_names, active.t0, plan.t[k],
                                              plan.q[k], plan.v[k], plan.a[k],
                                              self._base_frame))

    def _planner_for(self, msgs) -> MotionPlanner:
        """The planner of the tool the segments name (one per goal; empty -> default)."""
        tools = sorted({m.tool for m in msgs} - {""})
        if len(tools) > 1:
            raise MotionPlanningError("INVALID_GOAL", f"segments name several tools {tools}: "
                                      f"one tool per goal (split the program where it "
                                      f"changes tools)")
        name = tools[0] if tools else self._kin.tool.name
        if name not in self._planners:
            known = self._kin.model.tools
            if name not in known:
                raise MotionPlanningError("INVALID_GOAL", f"unknown tool '{name}' (tools: "
                                          f"{', '.join(sorted(known))})")
            self._planners[name] = MotionPlanner(Kinematics(tool=name), dt=self._planner.dt)
        return self._planners[name]

    def _collision_free(self, plan: MotionPlan) -> MotionPlan:
        """``plan`` if its path is free of self-collisions, else INVALID_GOAL naming the
        segment, the time and the links (checked before anything moves).

        A robot that already stands in contact (pushed there in torque mode, say) may
        move out of it: samples count from the first collision-free one on, so nothing
        wedges; a path that never gets free, or collides again, is refused.
        """
        tool = plan.kinematics.tool.name
        if tool not in self._checkers:
            self._checkers[tool] = SelfCollisionChecker(self._kin.model, tool)
        checker = self._checkers[tool]
        k = np.unique(np.r_[0:len(plan.t):math.ceil(len(plan.t) / MAX_COLLISION_CHECKS),
                            len(plan.t) - 1])
        collides = checker.in_collision_batch(plan.q[k])
        free = np.flatnonzero(~collides)
        if collides[0] and free.size:
            self.get_logger().warning("the robot starts in self-collision: moving out of it")
            collides[:free[0]] = False
        hits = np.flatnonzero(collides)
        if hits.size:
            i = int(k[hits[0]])
            segment = int(plan.segment_index[i])
            links = ", ".join(f"{a}-{b}" for a, b in checker.colliding_links(plan.q[i]))
            raise MotionPlanningError("INVALID_GOAL", f"segment {segment}: the robot would "
                                      f"collide with itself at t = {plan.t[i]:.3f} s ({links})",
                                      segment)
        return plan

    # --- goal pose ----------------------------------------------------------------------
    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self._guard_goal_pose(lambda: self._take_goal_pose(msg))

    def _take_goal_pose(self, msg: PoseStamped) -> None:
        if msg.header.frame_id not in ("", self._base_frame):
            raise MotionPlanningError("INVALID_GOAL", f"frame '{msg.header.frame_id}' is "
                                      f"not {self._base_frame}")
        try:
            X = matrix_from_pose(msg.pose, field="pose")
        except MessageConversionError as exc:
            raise MotionPlanningError("INVALID_GOAL", str(exc)) from None
        if self._active is None and not self._state_is_recent():
            # Right after start-up or subscribing: plan it with the first joint states
            # (bounded).
            self._pending_pose = (time.monotonic() + STATE_WAIT_S, X)
            self._state_wait_timer.reset()
            return
        self._plan_goal_pose(X)

    def _guard_goal_pose(self, take: Callable[[], None]) -> None:
        """Run ``take``; a refused or failed goal pose is logged (a message never kills
        the node)."""
        try:
            take()
        except MotionPlanningError as exc:
            self.get_logger().warning(f"{names.GOAL_POSE} refused ({exc.code}): {exc}")
        except Exception as exc:  # noqa: BLE001 -- a message must never kill the node
            self.get_logger().error(f"{names.GOAL_POSE} failed: {exc!r}")

    def _plan_goal_pose(self, X: np.ndarray) -> None:
        """PTP to tool0 pose X (base_link), preempting whatever runs."""
        t0, q, v, a = self._start()
        plan = self._planner.plan([MotionSegment.ptp(X_BT=X)], q, v, a)
        self._begin(self._collision_free(plan), t0, names.GOAL_POSE)

    def _wait_pending_pose(self) -> None:
        """Timer (steady, STATE_POLL_S) while a goal pose waits for its first state."""
        if self._pending_pose is None:
            self._state_wait_timer.cancel()
            return
        deadline, X = self._pending_pose
        if self._active is not None or self._state_is_recent():
            self._pending_pose = None
            self._state_wait_timer.cancel()
            self._guard_goal_pose(lambda: self._plan_goal_pose(X))
        elif time.monotonic() > deadline:
            self._pending_pose = None
            self._state_wait_timer.cancel()
            self._guard_goal_pose(self._no_states)

    def _no_states(self) -> None:
        raise MotionPlanningError("INVALID_GOAL", f"no {names.JOINT_STATES} within "
                                  f"{STATE_WAIT_S:.0f} s: is sim_robot running?")

    # --- action -------------------------------------------------------------------------
    def _on_goal(self, _goal: ExecuteMotion.Goal) -> GoalResponse:
        """Accept a goal unless a motion runs or an accepted goal is still before its
        motion (waiting for a state, planning): a second goal then is rejected here, not
        accepted and aborted with "another motion is running"."""
        if self._active is not None or self._goals_accepted:
            self.get_logger().warning("goal rejected: a motion is running (cancel it first)")
            return GoalResponse.REJECT
        self._goals_accepted += 1
        return GoalResponse.ACCEPT

    async def _sleep(self, seconds: float) -> None:
        await node_sleep(self, seconds)

    async def _wait_for_state(self) -> None:
        """Bounded wait (wall clock) for fresh joint states (discovery after start-up)."""
        started = time.monotonic()
        wall = steady_clock()
        while time.monotonic() - started < STATE_WAIT_S and not self._state_is_recent():
            quick = time.monotonic() - started < STATE_QUICK_POLL_S
            await node_sleep(self, STATE_POLL_S if quick else 0.02, wall)

    async def _execute(self, goal_handle) -> ExecuteMotion.Result:
        self._goals_running += 1
        try:
            return await self._run_goal(goal_handle)
        finally:
            self._goals_running -= 1
            self._goals_accepted = max(self._goals_accepted - 1, 0)
            self._release_memory(after=goal_handle)

    async def _run_goal(self, goal_handle) -> ExecuteMotion.Result:
        result = ExecuteMotion.Result()
        await self._wait_for_state()
        try:
            msgs = goal_handle.request.segments
            segments = [segment_from_msg(s, k) for k, s in enumerate(msgs)]
            planner = self._planner_for(msgs)
            if self._active is not None:
                raise MotionPlanningError("INVALID_GOAL", "another motion is running")
            t0, q, v, a = self._start()
            plan = self._collision_free(planner.plan(segments, q, v, a))
            active = self._begin(plan, t0, "goal")
            active.deviation = Deviation(plan, active.stream)
            active.goal_handle, active.finished = goal_handle, Future()
        except MotionPlanningError as exc:
            result.error_code.val = ERROR_CODE_VALUES.get(exc.code, ErrorCodes.FAILURE)
            result.message = str(exc)
            goal_handle.abort()
            return result
        except Exception as exc:
            self.get_logger().error(f"goal failed: {exc!r}")
            result.error_code.val = ErrorCodes.FAILURE
            result.message = f"internal error: {exc}"
            goal_handle.abort()
            return result
        try:
            return await self._follow(goal_handle, active, result)
        finally:
            del active
            self._release_memory()

    def _release_memory(self, after: object | None = None) -> None:
        """Give freed memory back to the system (``bench/bench_memory.py``) at the next
        poll (DROPPED_POLL_S), or once ``after`` (an ended goal: its request, a
        5,000-segment program is 7 MB of Python objects, is freed when the action server
        drops it) is gone; never while a motion streams (a window would be late), then
        when it has ended. Never in the callback that asks: a release takes 20-90 ms
        (gc of the whole heap), which the goal's result or a goal pose's first window
        would wait for."""
        if after is None:
            self._memory.soon()
        else:
            self._memory.after(after)
        if self._memory_timer.is_canceled():
            self._memory_timer.reset()

    def _poll_memory(self) -> None:
        """Timer (steady, DROPPED_POLL_S) while a release is pending."""
        self._memory.poll(busy=self._active is not None)
        if not self._memory.pending:
            self._memory_timer.cancel()
        elif self._memory_timer.is_canceled():
            self._memory_timer.reset()

    async def _follow(self, goal_handle, active: Active, result: ExecuteMotion.Result):
        started = active.t0
        # The stream timer runs the goal from here (windows, cancel, feedback: _stream)
        # and sets the Future once the goal's last plan is no longer streamed.
        active = await active.finished
        # From the plan's start to its last sample (stalls included), as the controller
        # ran it: not quantised by the window period in which the end is noticed.
        last = active.stream.last
        result.duration = (float(last.tau[-1]) if last is not None and last.reaches_end
                           else self._now()) - started
        if active.outcome:
            result.error_code.val = ErrorCodes.FAILURE
            result.message = active.outcome
            goal_handle.abort()
            return result
        deviation = active.deviation
        await self._sleep(SETTLE_S)
        self._take_states(into=deviation if self._active is None else None)
        if active.stopping:
            result.error_code.val = ErrorCodes.SUCCESS
            result.message = "canceled: stopped within the limits"
            goal_handle.canceled()
            return result
        overall, on_path, blend_excess = deviation.result()
        result.max_path_deviation = overall
        result.max_deviation_on_path = on_path
        result.max_blend_excess = blend_excess
        missed = self._arrival_error(active.plan)
        if missed:
            self.get_logger().error(f"goal failed: {missed}")
            result.error_code.val = ErrorCodes.FAILURE
            result.message = missed
            goal_handle.abort()
            return result
        result.error_code.val = ErrorCodes.SUCCESS
        result.message = (
            f"{len(active.plan.segments)} segments in {result.duration:.3f} s; simulated "
            f"tool0 max deviation {on_path * 1e3:.3f} mm on the programmed path, "
            f"{overall * 1e3:.3f} mm overall; blends "
            f"{'within' if blend_excess <= 0 else 'beyond'} their radii "
            f"(margin {-blend_excess * 1e3:.3f} mm)"
            + (f"; the stream stalled {active.stream.stalls} time(s) beyond the window lead "
               f"(the robot slowed down on the path)" if active.stream.stalls else ""))
        goal_handle.succeed()
        return result

    def _arrival_error(self, plan: MotionPlan) -> str:
        """Why the robot is not at the end of ``plan`` (ARRIVAL_TOLERANCE_RAD), '' when it is."""
        try:
            q = self._measured_q()
        except MotionPlanningError as exc:
            return f"the robot's arrival is unknown: {exc}"
        error = np.abs(q - plan.q[-1])
        j = int(np.argmax(error))
        if error[j] <= ARRIVAL_TOLERANCE_RAD:
            return ""
        return (f"the robot did not reach the end of the motion: {self._joint_names[j]} is "
                f"{error[j]:.4f} rad from it {SETTLE_S:g} s after the plan ended (tolerance "
                f"{ARRIVAL_TOLERANCE_RAD:g} rad): is {names.JTC} active and following "
                f"{names.JTC_JOINT_TRAJECTORY}?")


def main(args: list[str] | None = None) -> None:
    run_node(MotionServer, args)


if __name__ == "__main__":
    main()
