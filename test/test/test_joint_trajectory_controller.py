"""System tests: sim_robot's joint_trajectory_controller, driven as ros2_controllers' is.

Only standard types on the wire (trajectory_msgs, control_msgs): what MoveIt, the
ros2_controllers test nodes or rqt_joint_trajectory_controller send.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance, JointTrajectoryControllerState
from control_msgs.srv import QueryTrajectoryState
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import seconds_to_duration, seconds_to_time

START_TIMEOUT_S = 20.0
#: Bound on a goal's round trip (accept + run + result), beyond its own duration.
GOAL_SLACK_S = 15.0
REACHED_TOL_RAD = 2e-3
AT_REST_RAD_S = 1e-3
MODEL = default_model()
JOINTS = list(MODEL.joint_names)
HOME = np.array([0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0])


def _point(q, t: float, v=None) -> JointTrajectoryPoint:
    point = JointTrajectoryPoint(positions=[float(x) for x in q],
                                 time_from_start=seconds_to_duration(t))
    if v is not None:
        point.velocities = [float(x) for x in v]
    return point


def _trajectory(points, joints=JOINTS) -> JointTrajectory:
    return JointTrajectory(joint_names=list(joints), points=list(points))


class Controller:
    """A plain rclpy client of the joint_trajectory_controller."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.states: list[JointState] = []
        self.controller_states: list[JointTrajectoryControllerState] = []
        ros.node.create_subscription(JointState, names.JOINT_STATES, self.states.append,
                                     qos.STATE)
        ros.node.create_subscription(JointTrajectoryControllerState, names.JTC_CONTROLLER_STATE,
                                     self.controller_states.append, 10)
        self.topic = ros.node.create_publisher(JointTrajectory, names.JTC_JOINT_TRAJECTORY, 1)
        self.action = ActionClient(ros.node, FollowJointTrajectory,
                                   names.JTC_FOLLOW_JOINT_TRAJECTORY)

    @property
    def q(self) -> np.ndarray:
        return np.array(self.states[-1].position)

    @property
    def v(self) -> np.ndarray:
        return np.array(self.states[-1].velocity)

    def send(self, goal: FollowJointTrajectory.Goal):
        future = self.action.send_goal_async(goal)
        assert self.ros.spin_until(future.done, GOAL_SLACK_S), "goal not answered"
        handle = future.result()
        assert handle.accepted
        return handle

    def result(self, handle, timeout_s: float) -> FollowJointTrajectory.Result:
        future = handle.get_result_async()
        assert self.ros.spin_until(future.done, timeout_s + GOAL_SLACK_S), "no result"
        return future.result().result

    def run(self, trajectory: JointTrajectory, **fields) -> FollowJointTrajectory.Result:
        goal = FollowJointTrajectory.Goal(trajectory=trajectory, **fields)
        duration = max((p.time_from_start.sec for p in trajectory.points), default=0)
        return self.result(self.send(goal), duration)

    def settle(self, timeout_s: float = 10.0) -> None:
        n = len(self.states)
        assert self.ros.spin_until(lambda: len(self.states) > n + 25 and
                                   np.abs(self.v).max() < AT_REST_RAD_S, timeout_s), self.v


@pytest.fixture
def jtc(ros):
    proc = ros.start("sim_robot")
    client = Controller(ros)
    assert ros.spin_until(lambda: (len(client.states) > 5 and client.action.server_is_ready()
                                   and client.topic.get_subscription_count() > 0)
                          or not proc.alive(), START_TIMEOUT_S), proc.tail()
    yield client
    assert proc.alive(), proc.tail()


def test_a_four_point_trajectory_on_the_topic_is_followed(jtc):
    """As ros2_controllers_test_nodes' publisher does: positions only, depth-1 publisher."""
    targets = [HOME + d for d in (np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.4]),
                                  np.array([-0.2, 0.1, -0.1, -0.3, 0.2, -0.4]),
                                  np.array([0.1, 0.2, 0.2, 0.1, 0.1, 0.1]),
                                  np.array([0.05, 0.05, -0.05, 0.0, 0.0, 0.0]))]
    msg = _trajectory([_point(q, 1.0 + k) for k, q in enumerate(targets)], JOINTS[::-1])
    for point in msg.points:
        point.positions = point.positions[::-1]
    t0 = jtc.ros.node.get_clock().now().nanoseconds * 1e-9
    jtc.topic.publish(msg)
    seen = {}
    checked = [len(jtc.states)]

    def passed_all() -> bool:
        """Every state received since the last check (a loaded client takes them in
        bursts), each point passed in order."""
        for msg in jtc.states[checked[0]:]:
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - t0
            q = np.array(msg.position)
            for k, target in enumerate(targets):
                if k not in seen and np.abs(q - target).max() < 0.02:
                    seen[k] = t
        checked[0] = len(jtc.states)
        return len(seen) == len(targets) and np.abs(jtc.v).max() < AT_REST_RAD_S
    assert jtc.ros.spin_until(passed_all, 4.0 + GOAL_SLACK_S), seen
    assert sorted(seen) == [0, 1, 2, 3]
    assert [seen[k] for k in range(4)] == sorted(seen.values()), "points in order"
    np.testing.assert_allclose(jtc.q, targets[-1], atol=REACHED_TOL_RAD)
    assert jtc.ros.spin_until(lambda: len(jtc.controller_states) > 2, 5.0)
    state = jtc.controller_states[-1]
    assert list(state.joint_names) == JOINTS
    np.testing.assert_allclose(state.reference.positions, targets[-1], atol=1e-9)


def test_follow_joint_trajectory_succeeds_within_tolerances(jtc):
    target = HOME + np.array([0.3, -0.2, 0.25, -0.4, 0.3, 0.5])
    tolerance = [JointTolerance(name=j, position=0.01) for j in JOINTS]
    result = jtc.run(_trajectory([_point(HOME + 0.5 * (target - HOME), 0.8, np.zeros(6)),
                                  _point(target, 1.6, np.zeros(6))]),
                     path_tolerance=tolerance,
                     goal_tolerance=[JointTolerance(name=j, position=REACHED_TOL_RAD)
                                     for j in JOINTS],
                     goal_time_tolerance=Duration(sec=1))
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
    assert result.error_string == "Goal successfully reached!"
    jtc.settle()
    np.testing.assert_allclose(jtc.q, target, atol=REACHED_TOL_RAD)


def test_an_impossibly_fast_trajectory_violates_the_path_tolerance_and_stops(jtc):
    fast = HOME + np.array([2.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    result = jtc.run(_trajectory([_point(fast, 0.05)]),
                     path_tolerance=[JointTolerance(name="joint_a1", position=0.05)])
    assert result.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED
    assert "joint_a1 position error" in result.error_string
    jtc.settle()
    assert np.abs(jtc.q[0] - fast[0]) > 0.5, "stopped on the way, not at the target"


def test_a_goal_tolerance_missed_past_goal_time_is_reported(jtc):
    far = HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.5])
    result = jtc.run(_trajectory([_point(far, 0.05)]),
                     goal_tolerance=[JointTolerance(name="joint_a6", position=1e-4)],
                     goal_time_tolerance=seconds_to_duration(0.02))
    assert result.error_code == FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED
    assert "goal_time_tolerance exceeding by" in result.error_string


def test_a_new_goal_preempts_the_running_one(jtc):
    first = jtc.send(FollowJointTrajectory.Goal(trajectory=_trajectory(
        [_point(HOME + 0.6, 4.0)])))
    jtc.ros.spin_for(0.5)
    second_target = HOME + np.array([-0.2, 0.1, 0.0, 0.2, 0.0, -0.2])
    result = jtc.run(_trajectory([_point(second_target, 1.5)]))
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
    old = jtc.result(first, 1.0)
    assert old.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert "preempted" in old.error_string
    jtc.settle()
    np.testing.assert_allclose(jtc.q, second_target, atol=REACHED_TOL_RAD)


def test_a_topic_trajectory_preempts_a_goal(jtc):
    handle = jtc.send(FollowJointTrajectory.Goal(trajectory=_trajectory(
        [_point(HOME + 0.6, 4.0)])))
    jtc.ros.spin_for(0.3)
    jtc.topic.publish(_trajectory([_point(HOME, 1.0)]))
    result = jtc.result(handle, 1.0)
    assert result.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert "preempted" in result.error_string
    jtc.settle()
    np.testing.assert_allclose(jtc.q, HOME, atol=REACHED_TOL_RAD)


def test_cancel_comes_to_rest_smoothly_and_holds(jtc):
    handle = jtc.send(FollowJointTrajectory.Goal(trajectory=_trajectory(
        [_point(HOME + np.array([1.2, -0.5, 0.5, 1.0, -0.8, 1.5]), 3.0)])))
    jtc.ros.spin_for(1.2)
    moving = np.abs(jtc.v).max()
    assert moving > 0.1
    future = handle.cancel_goal_async()
    assert jtc.ros.spin_until(future.done, 5.0)
    result_future = handle.get_result_async()
    assert jtc.ros.spin_until(result_future.done, 5.0)
    assert result_future.result().status == 5, "CANCELED"
    start = len(jtc.states)
    jtc.settle()
    v = np.array([m.velocity for m in jtc.states[start - 5:]])
    dv = np.diff(v, axis=0) * 250.0
    assert (np.abs(dv) <= MODEL.a_max * 1.2 + 0.5).all(), "decelerates within the limits"
    held = jtc.q.copy()
    jtc.ros.spin_for(0.5)
    np.testing.assert_allclose(jtc.q, held, atol=1e-4)
    assert np.abs(held - (HOME + np.array([1.2, -0.5, 0.5, 1.0, -0.8, 1.5]))).max() > 0.1


@pytest.mark.parametrize("make,code,text", [
    (lambda: _trajectory([_point(HOME, 1.0)], JOINTS[:5] + ["joint_x"]),
     FollowJointTrajectory.Result.INVALID_JOINTS, "unknown joints"),
    (lambda: _trajectory([_point(HOME, 1.0)], JOINTS[:5]),
     FollowJointTrajectory.Result.INVALID_JOINTS, "missing"),
    (lambda: _trajectory([_point(HOME, 1.0), _point(HOME, 1.0)]),
     FollowJointTrajectory.Result.INVALID_GOAL, "not strictly increasing"),
    (lambda: _trajectory([_point(HOME + np.array([0, math.nan, 0, 0, 0, 0]), 1.0)]),
     FollowJointTrajectory.Result.INVALID_GOAL, "not finite"),
    (lambda: _trajectory([_point(HOME + np.array([0, 20.0, 0, 0, 0, 0]), 1.0)]),
     FollowJointTrajectory.Result.INVALID_GOAL, "outside its limits"),
    (lambda: _trajectory([]), FollowJointTrajectory.Result.INVALID_GOAL, "no points"),
])
def test_bad_goals_are_refused_before_anything_moves(jtc, make, code, text):
    before = jtc.q.copy()
    result = jtc.run(make())
    assert result.error_code == code, result.error_string
    assert text in result.error_string
    jtc.topic.publish(make())
    jtc.ros.spin_for(0.3)
    np.testing.assert_allclose(jtc.q, before, atol=1e-4)


def test_an_old_header_timestamp_is_refused(jtc):
    msg = _trajectory([_point(HOME + 0.1, 1.0)])
    past = jtc.ros.node.get_clock().now().nanoseconds * 1e-9 - 10.0
    msg.header.stamp = seconds_to_time(past)
    result = jtc.run(msg)
    assert result.error_code == FollowJointTrajectory.Result.OLD_HEADER_TIMESTAMP
    assert "ends in the past" in result.error_string


def test_a_future_header_stamp_is_waited_for(jtc):
    target = HOME + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    msg = _trajectory([_point(target, 0.5)])
    start = jtc.ros.node.get_clock().now().nanoseconds * 1e-9 + 1.0
    msg.header.stamp = seconds_to_time(start)
    jtc.topic.publish(msg)
    def sim_time() -> float:
        stamp = jtc.states[-1].header.stamp
        return stamp.sec + stamp.nanosec * 1e-9
    assert jtc.ros.spin_until(lambda: sim_time() > start - 0.2, 10.0)
    assert np.abs(jtc.q - HOME).max() < 1e-3, "not moved before the start stamp"
    assert jtc.ros.spin_until(lambda: sim_time() > start + 0.5, 10.0)
    jtc.settle()
    np.testing.assert_allclose(jtc.q, target, atol=REACHED_TOL_RAD)


def test_query_state_samples_the_running_trajectory(jtc):
    """control_msgs/QueryTrajectoryState as ros2_controllers' controller serves it: the
    reference the running trajectory commands at a time, every joint in the controller's
    order; success false while holding, with the reason."""
    client = jtc.ros.node.create_client(QueryTrajectoryState, names.JTC_QUERY_STATE,
                                        qos_profile=qos.SERVICES)
    assert client.wait_for_service(timeout_sec=START_TIMEOUT_S)

    def query(t: float) -> QueryTrajectoryState.Response:
        future = client.call_async(QueryTrajectoryState.Request(time=seconds_to_time(t)))
        assert jtc.ros.spin_until(future.done, GOAL_SLACK_S), "query not answered"
        return future.result()

    def now() -> float:
        return jtc.ros.node.get_clock().now().nanoseconds * 1e-9

    holding = query(now())
    assert not holding.success and "holding" in holding.message
    assert list(holding.name) == JOINTS
    np.testing.assert_allclose(holding.position, HOME, atol=1e-12)
    p1 = HOME + np.array([0.2, -0.1, 0.15, 0.3, -0.2, 0.25])
    p2 = HOME + np.array([-0.1, 0.1, 0.05, -0.2, 0.1, -0.15])
    start = now() + 1.0
    trajectory = _trajectory([_point(p1, 4.0), _point(p2, 5.0)])
    trajectory.header.stamp = seconds_to_time(start)
    handle = jtc.send(FollowJointTrajectory.Goal(trajectory=trajectory))
    # Linear p1 -> p2 from start + 4 s on, whenever the goal took over (a loaded host may
    # deliver it seconds late: the segment from p1 does not depend on when).
    deadline = time.monotonic() + 5.0 + GOAL_SLACK_S
    while not (middle := query(start + 4.5)).success:
        assert "holding" in middle.message or "queued" in middle.message, middle.message
        assert time.monotonic() < deadline, "the goal never ran"
        jtc.ros.spin_for(0.05)
    assert middle.message == "" and list(middle.name) == JOINTS
    np.testing.assert_allclose(middle.position, 0.5 * (p1 + p2), atol=1e-6)
    np.testing.assert_allclose(middle.velocity, p2 - p1, atol=1e-6)
    np.testing.assert_allclose(middle.acceleration, np.zeros(6), atol=1e-9)
    result = jtc.result(handle, 6.0)
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
    after = query(now())
    assert not after.success and "holding" in after.message
    np.testing.assert_allclose(after.position, p2, atol=1e-12), "held at the last point"
