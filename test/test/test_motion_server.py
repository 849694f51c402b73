"""System tests: sim_robot + kinematics_server + motion_server, driven over DDS."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseStamped
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState

from kr6_description.poses import rotation_angle
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import matrix_from_pose, pose_from_matrix
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import ErrorCodes, MotionSegment
from kr6_kinematics.kinematics import Kinematics
from kr6_system_tests.harness import subscribes

START_TIMEOUT_S = 30.0
MOTION_TIMEOUT_S = 30.0
SETTLE_POSITION_TOL_M = 0.5e-3
SETTLE_ROTATION_TOL_RAD = 1e-3
FINE_PATH_TOL_M = 1e-3
#: When the host stalls motion_server beyond its window lead (the result says so), the
#: robot slows down and speeds up again on the path: that costs up to a few millimetres
#: of servo lag (seen: 3.0 mm in CI), a bent path would cost tens.
STALLED_PATH_TOL_M = 6e-3
STILL_TOL_RAD = 1e-4
#: A host stall of the streamer this long must not starve the robot (issue: 100 ms).
STALL_S = 0.1
SETTLE_TIMEOUT_S = 10.0
#: Bound of pushing A2 into its end stop until the test sees it there (s).
PUSH_TIMEOUT_S = 10.0
#: The robot follows a jerk-limited profile: |dv| <= a_max dt, plus tracking slack.
ACCEL_TOL = 1.05


class Stack:
    def __init__(self, ros, motion_args: list[str] | None = None) -> None:
        self.ros = ros
        self.procs = {name: ros.start(name, ros_args=motion_args
                                      if name == "motion_server" else None)
                      for name in ("sim_robot", "kinematics_server", "motion_server")}
        self.kin = Kinematics()
        self.states: list[JointState] = []
        ros.node.create_subscription(JointState, names.JOINT_STATES, self.states.append,
                                     qos.STATE)
        self.goal_pub = ros.node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
        self.action = ActionClient(ros.node, ExecuteMotion, names.EXECUTE_MOTION)
        ok = ros.spin_until(lambda: self.action.server_is_ready() and len(self.states) > 10
                            and self.goal_pub.get_subscription_count() > 0
                            or any(not p.alive() for p in self.procs.values()),
                            START_TIMEOUT_S)
        assert ok and all(p.alive() for p in self.procs.values()), self.logs()

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{p.tail()}" for n, p in self.procs.items())

    @property
    def q(self) -> np.ndarray:
        return np.array(self.states[-1].position)

    def tool0(self) -> np.ndarray:
        return self.kin.forward_kinematics(self.q)

    def send(self, segments: list[MotionSegment], feedback=None):
        future = self.action.send_goal_async(ExecuteMotion.Goal(segments=segments),
                                             feedback_callback=feedback)
        assert self.ros.spin_until(future.done, 10.0)
        handle = future.result()
        assert handle.accepted
        return handle

    def run(self, segments: list[MotionSegment], feedback=None) -> ExecuteMotion.Result:
        handle = self.send(segments, feedback)
        result = handle.get_result_async()
        assert self.ros.spin_until(result.done, MOTION_TIMEOUT_S), self.logs()
        return result.result().result


@pytest.fixture
def stack(ros):
    s = Stack(ros)
    yield s
    assert all(p.alive() for p in s.procs.values()), s.logs()


def _target(stack: Stack, dp, q=None) -> np.ndarray:
    X = stack.kin.forward_kinematics(stack.q if q is None else q).copy()
    X[:3, 3] += dp
    return X


def _path_tol(message: str) -> float:
    """FINE_PATH_TOL_M, or STALLED_PATH_TOL_M when the host stalled the streamer beyond
    its window lead besides (the result says so)."""
    return STALLED_PATH_TOL_M if "stream stalled" in message else FINE_PATH_TOL_M


def _lin(X: np.ndarray, **kw) -> MotionSegment:
    return MotionSegment(type=MotionSegment.LIN, pose=pose_from_matrix(X), **kw)


def test_goal_pose_moves_the_simulated_tool_there(stack):
    X_goal = _target(stack, [0.1, -0.15, -0.1])
    msg = PoseStamped(pose=pose_from_matrix(X_goal))
    msg.header.frame_id = "base_link"
    stack.goal_pub.publish(msg)

    def settled() -> bool:
        return np.linalg.norm(stack.tool0()[:3, 3] - X_goal[:3, 3]) <= SETTLE_POSITION_TOL_M
    assert stack.ros.spin_until(settled, SETTLE_TIMEOUT_S), stack.logs()
    stack.ros.spin_for(0.5)
    X = stack.tool0()
    assert np.linalg.norm(X[:3, 3] - X_goal[:3, 3]) <= SETTLE_POSITION_TOL_M, stack.logs()
    assert rotation_angle(X[:3, :3], X_goal[:3, :3]) <= SETTLE_ROTATION_TOL_RAD


def test_lin_program_on_the_simulated_robot_stays_on_the_path(stack):
    X0 = stack.tool0()
    X1 = _target(stack, [0.0, 0.2, -0.15])
    X2 = _target(stack, [0.15, 0.2, -0.15])
    feedback = []
    result = stack.run([_lin(X1), _lin(X2, blend_radius=0.0), _lin(X0)],
                       lambda msg: feedback.append(msg.feedback))
    assert result.error_code.val == ErrorCodes.SUCCESS, result.message
    assert 0 < result.max_path_deviation <= _path_tol(result.message), result.message
    assert result.duration > 0
    # Feedback every window period: progress rising to 1, the segments in order, the
    # setpoint a joint state of the robot's joints.
    progress = [f.progress for f in feedback]
    assert len(feedback) >= 0.5 * result.duration / 0.1, len(feedback)
    assert progress == sorted(progress) and progress[-1] == pytest.approx(1.0, abs=0.05)
    segments = [f.segment_index for f in feedback]
    assert segments == sorted(segments) and set(segments) == {0, 1, 2}
    assert list(feedback[0].setpoint.name) == list(stack.kin.model.joint_names)


@pytest.mark.parametrize("stalled", ["motion_server", "sim_robot"])
def test_a_host_stall_does_not_bend_the_path(stack, stalled):
    X1 = _target(stack, [0.0, -0.3, 0.0])
    handle = stack.send([_lin(X1, cartesian_velocity=0.5)])
    stack.ros.spin_for(0.25)
    pid = stack.procs[stalled].pid
    os.kill(pid, signal.SIGSTOP)
    time.sleep(STALL_S)
    os.kill(pid, signal.SIGCONT)
    future = handle.get_result_async()
    assert stack.ros.spin_until(future.done, MOTION_TIMEOUT_S)
    result = future.result().result
    assert result.error_code.val == ErrorCodes.SUCCESS, result.message
    assert result.max_path_deviation <= _path_tol(result.message), result.message


def test_rejected_goals_leave_the_robot_still(stack):
    q_before = stack.q
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 1.0]
    bad_quat = Pose()
    bad_quat.orientation.w = 1.1
    cases = {
        ErrorCodes.NO_IK_SOLUTION: [MotionSegment(type=MotionSegment.PTP,
                                                  pose=pose_from_matrix(far))],
        ErrorCodes.JOINT_LIMITS_VIOLATED: [MotionSegment(type=MotionSegment.PTP,
                                                         joint_target=[0, 0, 3.0, 0, 0, 0])],
        ErrorCodes.INVALID_GOAL: [MotionSegment(type=MotionSegment.LIN, pose=bad_quat)],
    }
    for code, segments in cases.items():
        result = stack.run(segments)
        assert result.error_code.val == code, result.message
        assert result.message
    unknown = MotionSegment()
    unknown.type = 7
    assert stack.run([unknown]).error_code.val == ErrorCodes.INVALID_GOAL
    stack.ros.spin_for(0.3)
    np.testing.assert_allclose(stack.q, q_before, atol=STILL_TOL_RAD)
    v = np.array(stack.states[-1].velocity)
    assert np.max(np.abs(v)) < STILL_TOL_RAD


def test_cancel_decelerates_to_a_stop(stack):
    q_goal = stack.q + np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    handle = stack.send([MotionSegment(type=MotionSegment.PTP, joint_target=q_goal.tolist(),
                                       velocity_scaling=0.5)])
    stack.ros.spin_for(0.5)
    cancel = handle.cancel_goal_async()
    assert stack.ros.spin_until(cancel.done, 5.0)
    future = handle.get_result_async()
    assert stack.ros.spin_until(future.done, MOTION_TIMEOUT_S)
    assert "canceled" in future.result().result.message
    stack.ros.spin_for(0.5)
    assert abs(stack.q[0] - q_goal[0]) > 0.1
    assert np.max(np.abs(stack.states[-1].velocity)) < 1e-2


def test_goal_pose_preempts_a_running_goal_smoothly(stack):
    X_far = _target(stack, [0.0, -0.3, -0.2])
    start = len(stack.states)
    handle = stack.send([_lin(X_far, cartesian_velocity=0.3)])
    assert stack.ros.spin_until(lambda: np.abs(stack.states[-1].velocity).max() > 0.05,
                                MOTION_TIMEOUT_S), "the goal never started moving"
    X_new = _target(stack, [0.1, 0.1, 0.0])
    msg = PoseStamped(pose=pose_from_matrix(X_new))
    stack.goal_pub.publish(msg)
    future = handle.get_result_async()
    assert stack.ros.spin_until(future.done, MOTION_TIMEOUT_S)
    assert "preempted" in future.result().result.message
    stack.ros.spin_until(lambda: np.linalg.norm(stack.tool0()[:3, 3] - X_new[:3, 3])
                         <= SETTLE_POSITION_TOL_M, SETTLE_TIMEOUT_S)
    X = stack.tool0()
    assert np.linalg.norm(X[:3, 3] - X_new[:3, 3]) <= SETTLE_POSITION_TOL_M
    states = stack.states[start:]
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in states])
    v = np.array([m.velocity for m in states])
    dt = np.diff(stamps)[:, None]
    a_max = stack.kin.model.a_max
    assert len(v) > 50 and (dt > 0).all()
    assert np.all(np.abs(np.diff(v, axis=0)) <= a_max * dt * ACCEL_TOL + 1e-9), \
        "velocity jump of the simulated robot at the preemption"
    assert matrix_from_pose(msg.pose).shape == (4, 4)


#: The milling program on the simulated robot with a streamer stall injected (bench
#: motion: 0.17 mm outside blends, also with stalls of 0.3-1 s beyond the window lead:
#: the robot then slows down and speeds up again on the path (plan_stream); a bent path
#: would cost tens of millimetres).
MILLING_PATH_TOL_M = 0.6e-3


def test_move_program_runs_on_a_default_stack_with_a_host_stall(stack):
    """``./kr6 move program`` names the program's tool per segment: any motion_server runs
    it; a 100 ms stall of the streamer mid-program neither starves nor bends it."""
    import subprocess
    import sys
    cli = subprocess.Popen([sys.executable, "-m", "kr6_bringup_scripts.cli", "move",
                            "program"], env=stack.ros.lease.env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        moving = stack.ros.spin_until(lambda: np.abs(stack.states[-1].velocity).max() > 0.05,
                                      MOTION_TIMEOUT_S)
        assert moving, stack.logs()
        stack.ros.spin_for(2.0)
        pid = stack.procs["motion_server"].pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STALL_S)
        os.kill(pid, signal.SIGCONT)
        assert stack.ros.spin_until(lambda: cli.poll() is not None, MOTION_TIMEOUT_S + 60)
    finally:
        if cli.poll() is None:
            cli.kill()
    out = cli.stdout.read()
    assert cli.returncode == 0, out
    assert "error_code 1:" in out, out
    on_path = float(out.split("max deviation ")[1].split(" mm")[0]) * 1e-3
    assert on_path <= (STALLED_PATH_TOL_M if "stream stalled" in out
                       else MILLING_PATH_TOL_M), out


def test_segments_name_their_tool(stack):
    X = _target(stack, [0.05, 0.0, 0.0])
    unknown = _lin(X, tool="drill")
    result = stack.run([unknown])
    assert result.error_code.val == ErrorCodes.INVALID_GOAL
    assert "unknown tool 'drill'" in result.message and "milling_spindle" in result.message
    mixed = [_lin(X, tool="milling_spindle"), _lin(_target(stack, [0.0, 0.0, 0.0]), tool="none")]
    result = stack.run(mixed)
    assert result.error_code.val == ErrorCodes.INVALID_GOAL and "one tool" in result.message
    spindle = Kinematics(tool="milling_spindle")
    X_tcp = spindle.forward_kinematics(stack.q).copy()
    X_tcp[:3, 3] += [0.05, 0.05, 0.0]
    result = stack.run([_lin(X_tcp, tool="milling_spindle")])
    assert result.error_code.val == ErrorCodes.SUCCESS, result.message
    stack.ros.spin_for(0.3)
    np.testing.assert_allclose(spindle.forward_kinematics(stack.q)[:3, 3], X_tcp[:3, 3],
                               atol=SETTLE_POSITION_TOL_M)


def test_a_robot_pushed_into_its_end_stop_takes_the_next_goal(stack):
    """Issue 11: full drive torque into A2's end stop for a second: the joint stays within
    the 0.5 deg band; the next goal pose plans from the limit and succeeds, and so does
    one after /kr6/sim/reset."""
    import math
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    from kr6_description.ros.client import call_service
    from kr6_dynamics.dynamics import Dynamics
    effort = stack.ros.node.create_publisher(Float64MultiArray, names.EFFORT_COMMAND,
                                             qos.COMMAND)
    assert stack.ros.spin_until(lambda: effort.get_subscription_count() > 0, 10.0)
    model = stack.kin.model
    tau = Dynamics().gravity_torques(stack.q)
    tau[1] = -model.tau_max[1] * 10.0
    worst = 0.0

    def push() -> bool:
        nonlocal worst
        effort.publish(Float64MultiArray(data=tau.tolist()))
        stack.ros.spin_for(0.01)
        worst = max(worst, model.q_min[1] - stack.q[1])
        return worst > 0.0
    # Pushed until this test sees A2 past its limit (bounded: the first commands may
    # leave before sim_robot's reader matched, and this test's reader may lag), then a
    # second more against the stop.
    assert stack.ros.spin_until(push, PUSH_TIMEOUT_S), stack.logs()
    for _ in range(100):
        push()
    assert 0.0 < worst <= math.radians(0.5), math.degrees(worst)
    stack.ros.spin_for(0.5)
    reset = stack.ros.node.create_client(Trigger, names.SIM_RESET)
    for attempt in ("from the end stop", "after a reset"):
        # (A2 at its lower limit may touch the base in the URDF's coarse cylinders: the
        # robot then moves out of that contact, as motion_server allows.)
        X_goal = _target(stack, [0.0, 0.0, 0.0], q=np.array([0.1, -0.6, 0.4, 0.0, 0.8, 0.0]))
        stack.goal_pub.publish(PoseStamped(pose=pose_from_matrix(X_goal)))
        assert stack.ros.spin_until(lambda: np.linalg.norm(stack.tool0()[:3, 3] - X_goal[:3, 3])
                                    <= SETTLE_POSITION_TOL_M, SETTLE_TIMEOUT_S), \
            f"{attempt}\n{stack.logs()}"
        res = call_service(stack.ros.executor, reset, Trigger.Request(), 5.0)
        assert res.success
        stack.ros.spin_for(0.5)


def test_a_path_through_the_robot_itself_is_refused_before_anything_moves(stack):
    """Issue 12: motion_server checks a plan's path for self-collision (coal)."""
    from kr6_kinematics.collision import SelfCollisionChecker
    folded = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])   # the spindle in the shoulder
    checker = SelfCollisionChecker(tool="milling_spindle")
    assert checker.in_collision(folded), "the test's target must collide"
    q_before = stack.q
    result = stack.run([MotionSegment(type=MotionSegment.PTP, joint_target=folded.tolist(),
                                      tool="milling_spindle")])
    assert result.error_code.val == ErrorCodes.INVALID_GOAL, result.message
    assert "collide with itself" in result.message
    stack.ros.spin_for(0.3)
    np.testing.assert_allclose(stack.q, q_before, atol=STILL_TOL_RAD)


def test_the_planned_tool_path_ends_at_the_goal(stack):
    """/kr6/planned_tool_path (nav_msgs/Path, latched): tool0 along the plan, for viewers."""
    from nav_msgs.msg import Path
    paths: list[Path] = []
    stack.ros.node.create_subscription(Path, names.PLANNED_TOOL_PATH, paths.append, qos.LATCHED)
    X_goal = _target(stack, [0.05, -0.05, 0.05])
    stack.goal_pub.publish(PoseStamped(pose=pose_from_matrix(X_goal)))
    assert stack.ros.spin_until(lambda: bool(paths), SETTLE_TIMEOUT_S), stack.logs()
    path = paths[-1]
    assert path.header.frame_id == "base_link" and len(path.poses) > 2
    end = matrix_from_pose(path.poses[-1].pose)
    np.testing.assert_allclose(end[:3, 3], X_goal[:3, 3], atol=1e-6)


def _reads_joint_states(ros) -> bool:
    """motion_server subscribes to /joint_states (by the graph)."""
    return subscribes(ros.node, "motion_server", names.JOINT_STATES)


def test_joint_states_are_read_from_a_goal_until_the_robot_idles(ros):
    """On the wall clock motion_server subscribes to /joint_states only while it needs
    them: not while idle from its start, from a goal pose on (which it plans from the
    first state that comes), until joint_states_keep after the motion; the next goal
    pose subscribes again and moves the robot as the first did."""
    stack = Stack(ros, motion_args=["-p", "joint_states_keep:=1.0"])
    assert ros.spin_until(lambda: "motion_server" in ros.node.get_node_names(),
                          START_TIMEOUT_S)
    assert not _reads_joint_states(ros), "subscribed while idle"
    for dp in ([0.05, -0.05, -0.05], [-0.05, 0.05, 0.05]):
        X_goal = _target(stack, dp)
        stack.goal_pub.publish(PoseStamped(pose=pose_from_matrix(X_goal)))
        assert ros.spin_until(lambda: _reads_joint_states(ros), SETTLE_TIMEOUT_S), \
            stack.logs()

        def settled(X_goal=X_goal) -> bool:
            return np.linalg.norm(stack.tool0()[:3, 3] - X_goal[:3, 3]) <= \
                SETTLE_POSITION_TOL_M
        assert ros.spin_until(settled, SETTLE_TIMEOUT_S), stack.logs()
        assert ros.spin_until(lambda: not _reads_joint_states(ros), SETTLE_TIMEOUT_S), \
            "still subscribed after joint_states_keep"
    assert all(p.alive() for p in stack.procs.values()), stack.logs()
