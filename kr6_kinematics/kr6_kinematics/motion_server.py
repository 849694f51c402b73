"""Node ``motion_server``: /kr6/execute_motion (ExecuteMotion) and /kr6/goal_pose.

Plans with :class:`kr6_kinematics.motion.MotionPlanner` and streams the plan to
``sim_robot`` as stamped ``/kr6/joint_setpoint`` messages (position + velocity) at
``stream_rate`` by absolute time: after a host stall the missed setpoints go out back
to back with their own stamps, and sim_robot plays them by stamp, so a stall may delay
the robot but never bends its path. The planned trajectory is published on
``/kr6/planned_trajectory``.

* An action goal is planned completely before anything moves; an invalid or
  unreachable goal ends at once with INVALID_GOAL / NO_IK_SOLUTION /
  JOINT_LIMITS_VIOLATED and a message. While a goal runs, further goals are rejected.
  Cancel decelerates to a stop within the limits. The result carries the execution
  time and the maximum deviation of the *simulated* tool0 (FK of ``/joint_states``)
  from the programmed path.
* A pose on ``/kr6/goal_pose`` (PoseStamped of tool0 in base_link) is a PTP there; it
  preempts whatever runs, smoothly, from the current state (a running action goal is
  aborted with a message saying so); its first setpoint goes out from the callback.

One single-threaded executor serves everything (the action's execute callback is a
coroutine that awaits, so goal poses and joint states are never held up by a running
goal); only the setpoint stream has a thread of its own.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.task import Future
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from kr6_description.ros.node_main import run_node
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import (MessageConversionError, matrix_from_pose,
                                             point_to_array, seconds_to_time,
                                             time_to_seconds)
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.msg import MotionSegment as MotionSegmentMsg
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import (MotionPlan, MotionPlanner, MotionPlanningError,
                                   MotionSegment, SegmentType)
from kr6_kinematics.motion_types import deviation_from_paths

ERROR_CODE_VALUES = {"INVALID_GOAL": ErrorCodes.INVALID_GOAL,
                     "NO_IK_SOLUTION": ErrorCodes.NO_IK_SOLUTION,
                     "JOINT_LIMITS_VIOLATED": ErrorCodes.JOINT_LIMITS_VIOLATED}
FEEDBACK_PERIOD_S = 0.04
#: After the last setpoint, wait this long for the robot to settle before measuring.
SETTLE_S = 0.3
#: Joint states older than this are not a valid start state for planning (s).
STATE_MAX_AGE_S = 0.5
#: How long a goal waits for the first joint states after start-up (s).
STATE_WAIT_S = 5.0


def segment_from_msg(msg: MotionSegmentMsg, k: int) -> MotionSegment:
    """The core's MotionSegment of a kr6_interfaces/MotionSegment (INVALID_GOAL if bad)."""
    try:
        kind = SegmentType(msg.type)
    except ValueError:
        raise MotionPlanningError("INVALID_GOAL", f"segment {k}: unknown type {msg.type} "
                                  f"(PTP=0, LIN=1, CIRC=2)", k) from None
    try:
        joint_target = None
        if kind == SegmentType.PTP and len(msg.joint_target) > 0:
            joint_target = np.array(msg.joint_target, dtype=float)
            if joint_target.shape != (6,) or not np.isfinite(joint_target).all():
                raise MessageConversionError("joint_target", "expected 6 finite values")
        X_BT = (None if joint_target is not None
                else matrix_from_pose(msg.pose, field=f"segments[{k}].pose"))
        p_via = (point_to_array(msg.via.position, f"segments[{k}].via")
                 if kind == SegmentType.CIRC else None)
    except MessageConversionError as exc:
        raise MotionPlanningError("INVALID_GOAL", f"segment {k}: {exc}", k) from None
    return MotionSegment(kind, X_BT=X_BT, joint_target=joint_target, p_via=p_via,
                         velocity_scaling=msg.velocity_scaling,
                         acceleration_scaling=msg.acceleration_scaling,
                         cartesian_velocity=msg.cartesian_velocity,
                         blend_radius=msg.blend_radius)


@dataclass
class Active:
    """A plan being streamed: ``t0`` its start on the monotonic clock (s)."""

    plan: MotionPlan
    t0: float
    owner: str
    done: threading.Event = field(default_factory=threading.Event)
    outcome: str = ""
    stopping: bool = False
    actual_t: list[float] = field(default_factory=list)
    actual_q: list[list[float]] = field(default_factory=list)


class MotionServer(Node):
    """Declares parameters, creates endpoints; streaming runs in its own thread."""

    def __init__(self) -> None:
        super().__init__("motion_server")
        tool = self.declare_parameter("tool", "", ParameterDescriptor(
            description="Tool whose TCP (tool0) the poses command; empty = the parameter "
                        "file's default", read_only=True)).value
        rate = self.declare_parameter("stream_rate", 250.0, ParameterDescriptor(
            description="Setpoint rate (Hz)", read_only=True, floating_point_range=[
                FloatingPointRange(from_value=10.0, to_value=2000.0)])).value
        self._lead = self.declare_parameter("stream_lead", 0.05, ParameterDescriptor(
            description="Setpoints are sent this far ahead of their stamps (s), so that a "
                        "late streaming thread (host stall, GIL) never starves the robot",
            read_only=True)).value
        self._robot_delay = self.declare_parameter("robot_delay", 0.1, ParameterDescriptor(
            description="sim_robot's setpoint_delay (s): the robot plays setpoints this "
                        "far behind their stamps", read_only=True)).value
        self._kin = Kinematics(tool=tool or None)
        self._planner = MotionPlanner(self._kin, dt=1.0 / rate)
        self._joint_names = list(self._kin.model.joint_names)
        self._dt = 1.0 / rate
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._active: Active | None = None
        self._next_tick = 0.0
        self._ros_minus_mono = time.time() - time.monotonic()
        self._state: tuple[float, np.ndarray] | None = None
        self._setpoint_pub = self.create_publisher(JointState, names.JOINT_SETPOINT,
                                                   qos.COMMAND)
        self._setpoint = JointState(name=self._joint_names)
        self._plan_pub = self.create_publisher(JointTrajectory, names.PLANNED_TRAJECTORY,
                                               qos.LATCHED)
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_states,
                                 qos.STATE)
        self.create_subscription(PoseStamped, names.GOAL_POSE, self._on_goal_pose,
                                 qos.COMMAND)
        self._action = ActionServer(self, ExecuteMotion, names.EXECUTE_MOTION,
                                    execute_callback=self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _h: CancelResponse.ACCEPT)
        self._running = True
        self._thread = threading.Thread(target=self._stream, name="motion_stream",
                                        daemon=True)
        self._thread.start()
        self.get_logger().info(f"streaming at {rate:.0f} Hz, tool '{self._kin.tool.name}'")

    # --- clock and state --------------------------------------------------------------
    def _ros_time(self, mono: float) -> float:
        return mono + self._ros_minus_mono

    def _on_joint_states(self, msg: JointState) -> None:
        if list(msg.name) != self._joint_names or len(msg.position) != 6:
            return
        stamp = time_to_seconds(msg.header.stamp)
        self._state = (time.monotonic(), np.array(msg.position))
        with self._lock:
            active = self._active
            if active is not None:
                active.actual_t.append(stamp - self._ros_time(active.t0) - self._robot_delay)
                active.actual_q.append(list(msg.position))

    def _start_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, a) to plan from: the streamed state if moving, else the robot's (lock held)."""
        if self._active is not None:
            return self._active.plan.evaluate(self._next_tick - self._active.t0)
        if self._state is None or time.monotonic() - self._state[0] > STATE_MAX_AGE_S:
            raise MotionPlanningError("INVALID_GOAL",
                                      f"no recent {names.JOINT_STATES}: is sim_robot running?")
        zero = np.zeros(6)
        return self._state[1], zero, zero

    # --- streaming --------------------------------------------------------------------
    def _begin(self, plan: MotionPlan, owner: str) -> Active:
        """Make ``plan`` the streamed one from the next tick (lock held)."""
        now = time.monotonic()
        idle = self._active is None
        if idle:
            self._next_tick = now
        else:
            self._active.outcome = self._active.outcome or f"preempted by {owner}"
            self._active.done.set()
        active = Active(plan, self._next_tick, owner)
        self._active = active
        if idle:
            # The first setpoint goes out now, not when the streaming thread wakes up.
            self._publish_setpoint(active, self._next_tick)
        self._wake.notify()
        return active

    def _publish_setpoint(self, active: Active, tick: float) -> None:
        """Publish the plan's state at ``tick`` and advance the schedule (lock held)."""
        msg = self._setpoint
        t = tick - active.t0
        q, v, _ = active.plan.evaluate(t)
        msg.header.stamp = seconds_to_time(self._ros_time(tick))
        msg.position = q.tolist()
        msg.velocity = v.tolist()
        self._setpoint_pub.publish(msg)
        self._next_tick = tick + self._dt
        if t >= active.plan.duration:
            self._active = None
            active.done.set()

    def _stream(self) -> None:
        while self._running:
            with self._wake:
                while self._running and self._active is None:
                    self._wake.wait(timeout=0.5)
                tick = self._next_tick
            delay = tick - self._lead - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            with self._lock:
                active = self._active
                if active is None or tick != self._next_tick:
                    continue
                self._publish_setpoint(active, tick)

    def _publish_plan(self, active: Active) -> None:
        """The planned trajectory on /kr6/planned_trajectory (call without the lock)."""
        plan = active.plan
        traj = JointTrajectory(joint_names=self._joint_names)
        traj.header.stamp = seconds_to_time(self._ros_time(active.t0))
        traj.header.frame_id = self._kin.model.base_frame
        for k in range(len(plan.t)):
            sec = int(plan.t[k])
            traj.points.append(JointTrajectoryPoint(
                positions=plan.q[k].tolist(), velocities=plan.v[k].tolist(),
                accelerations=plan.a[k].tolist(),
                time_from_start=Duration(sec=sec, nanosec=int((plan.t[k] - sec) * 1e9))))
        self._plan_pub.publish(traj)

    # --- goal pose ----------------------------------------------------------------------
    def _on_goal_pose(self, msg: PoseStamped) -> None:
        try:
            if msg.header.frame_id not in ("", self._kin.model.base_frame):
                raise MotionPlanningError("INVALID_GOAL", f"frame '{msg.header.frame_id}' is "
                                          f"not {self._kin.model.base_frame}")
            try:
                X = matrix_from_pose(msg.pose, field="pose")
            except MessageConversionError as exc:
                raise MotionPlanningError("INVALID_GOAL", str(exc)) from None
            with self._lock:
                q, v, a = self._start_state()
                plan = self._planner.plan([MotionSegment.ptp(X_BT=X)], q, v, a)
                active = self._begin(plan, f"{names.GOAL_POSE}")
            self._publish_plan(active)
        except MotionPlanningError as exc:
            self.get_logger().warning(f"{names.GOAL_POSE} refused ({exc.code}): {exc}")
        except Exception as exc:  # a message must never kill the node
            self.get_logger().error(f"{names.GOAL_POSE} failed: {exc!r}")

    # --- action -------------------------------------------------------------------------
    def _on_goal(self, _goal: ExecuteMotion.Goal) -> GoalResponse:
        with self._lock:
            busy = self._active is not None
        if busy:
            self.get_logger().warning("goal rejected: a motion is running (cancel it first)")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _sleep(self, seconds: float) -> None:
        """Wait without blocking the (single-threaded) executor."""
        done = Future()
        timer = self.create_timer(seconds, lambda: done.done() or done.set_result(None))
        try:
            await done
        finally:
            self.destroy_timer(timer)

    async def _wait_for_state(self) -> None:
        """Bounded wait for fresh joint states (discovery right after start-up)."""
        deadline = time.monotonic() + STATE_WAIT_S
        while time.monotonic() < deadline and (
                self._state is None or time.monotonic() - self._state[0] > STATE_MAX_AGE_S):
            await self._sleep(0.02)

    async def _execute(self, goal_handle) -> ExecuteMotion.Result:
        result = ExecuteMotion.Result()
        await self._wait_for_state()
        try:
            segments = [segment_from_msg(s, k) for k, s in enumerate(goal_handle.request.segments)]
            with self._lock:
                if self._active is not None:
                    raise MotionPlanningError("INVALID_GOAL", "another motion is running")
                q, v, a = self._start_state()
                plan = self._planner.plan(segments, q, v, a)
                active = self._begin(plan, "goal")
            self._publish_plan(active)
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
        return await self._follow(goal_handle, active, result)

    async def _follow(self, goal_handle, active: Active, result: ExecuteMotion.Result):
        start = time.monotonic()
        feedback = ExecuteMotion.Feedback()
        while not active.done.is_set():
            await self._sleep(FEEDBACK_PERIOD_S)
            if active.done.is_set():
                break
            if goal_handle.is_cancel_requested and not active.stopping:
                with self._lock:
                    if self._active is active:
                        q, v, a = self._start_state()
                        stop = self._planner.plan_stop(q, v, a)
                        active.plan, active.t0 = stop, self._next_tick
                        active.stopping = True
            t = time.monotonic() - active.t0
            k = int(np.clip(round(t / active.plan.dt), 0, len(active.plan.t) - 1))
            q, v, _ = active.plan.evaluate(t)
            feedback.segment_index = int(active.plan.segment_index[k])
            feedback.progress = float(min(1.0, t / active.plan.duration)) \
                if active.plan.duration > 0 else 1.0
            feedback.setpoint = JointState(name=self._joint_names, position=q.tolist(),
                                           velocity=v.tolist())
            goal_handle.publish_feedback(feedback)
        result.duration = time.monotonic() - start
        if active.outcome:
            result.error_code.val = ErrorCodes.FAILURE
            result.message = active.outcome
            goal_handle.abort()
            return result
        await self._sleep(SETTLE_S)
        overall, on_path, blend_excess = self._deviation(active)
        result.max_path_deviation = overall
        result.max_deviation_on_path = on_path
        result.max_blend_excess = blend_excess
        if active.stopping:
            result.error_code.val = ErrorCodes.SUCCESS
            result.message = "canceled: stopped within the limits"
            goal_handle.canceled()
            return result
        result.error_code.val = ErrorCodes.SUCCESS
        result.message = (
            f"{len(active.plan.segments)} segments in {result.duration:.3f} s; simulated "
            f"tool0 max deviation {on_path * 1e3:.3f} mm on the programmed path, "
            f"{overall * 1e3:.3f} mm overall; blends "
            f"{'within' if blend_excess <= 0 else 'beyond'} their radii "
            f"(margin {-blend_excess * 1e3:.3f} mm)")
        goal_handle.succeed()
        return result

    def _deviation(self, active: Active) -> tuple[float, float, float]:
        """Deviation (m) of the simulated tool0 from the programmed path.

        The robot plays the setpoints ``robot_delay`` behind their stamps, and later
        still after host stalls (it then slows down along the path), so each joint state
        is matched to the plan sample whose tool0 is nearest among those between the
        previous state's match and its nominal time (a monotonic time warp: the robot is
        never ahead of the plan). Its distance to that sample's programmed path counts.
        Returns (overall max, max outside blends, max excess over the blend radius
        inside blends); zeros where no Cartesian path is programmed.
        """
        with self._lock:
            t = np.array(active.actual_t)
            q = np.array(active.actual_q)
        plan = active.plan
        if active.stopping or len(t) == 0:
            return 0.0, 0.0, 0.0
        keep = t >= 0.0
        t, q = t[keep], q[keep]
        if len(t) == 0:
            return 0.0, 0.0, 0.0
        p_plan = plan.kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
        p_actual = plan.kinematics.forward_kinematics_batch(q)[:, :3, 3]
        nominal = np.clip(np.rint(t / plan.dt).astype(int), 0, len(plan.t) - 1)
        match = np.empty(len(t), dtype=int)
        previous = 0
        for i, k in enumerate(nominal):
            k = max(k, previous)
            window = p_plan[previous:k + 1] - p_actual[i]
            previous += int(np.argmin(np.einsum("ij,ij->i", window, window)))
            match[i] = previous
        d = deviation_from_paths(plan.kinematics, plan.paths, plan.segment_index[match],
                                 plan.blend[match], q)
        in_blend = plan.blend[match]
        radius = np.array([plan.segments[i].blend_radius for i in plan.segment_index[match]])

        def nanmax(x: np.ndarray) -> float:
            return float(np.nanmax(x)) if np.isfinite(x).any() else 0.0
        return nanmax(d), nanmax(d[~in_blend]), nanmax(d[in_blend] - radius[in_blend])

    def destroy_node(self) -> None:
        self._running = False
        with self._wake:
            self._wake.notify_all()
        self._thread.join(timeout=2.0)
        super().destroy_node()


#: GIL hand-over interval (s) of this process: the streaming thread must get the
#: interpreter within a fraction of its 4 ms period (CPython's default is 5 ms).
GIL_SWITCH_INTERVAL_S = 0.0005


def main(args: list[str] | None = None) -> None:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    run_node(MotionServer, args)

if __name__ == "__main__":
    main()
