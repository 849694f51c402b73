"""System tests: a separate node drives sim_robot over DDS in torque and position mode.

The joint_trajectory_controller itself: test_joint_trajectory_controller.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.ros.client import call_service
from kr6_description.ros.conversions import status_values
from kr6_dynamics.dynamics import Dynamics
from kr6_interfaces.srv import SetJointState

START_TIMEOUT_S = 20.0
SETTLE_TOL_RAD = 1e-3
HOLD_DRIFT_TOL_RAD = 2e-3
#: Bound (s) for the 1 Hz status to show a reader matched or gone (discovery on a busy host).
STATUS_TIMEOUT_S = 15.0
Q_TEST = np.array([0.3, -0.6, 0.4, 0.2, 1.0, -0.3])


class SimClient:
    """Publishers and subscribers of a test node talking to sim_robot."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.states: list[JointState] = []
        self.status: dict[str, str] = {}
        ros.node.create_subscription(JointState, names.JOINT_STATES, self.states.append,
                                     qos.STATE)
        ros.node.create_subscription(DiagnosticArray, names.SIM_STATUS, self._on_status,
                                     qos.STATE)
        self.effort = ros.node.create_publisher(Float64MultiArray, names.EFFORT_COMMAND,
                                                qos.COMMAND)
        self.trajectory = ros.node.create_publisher(JointTrajectory, names.JTC_JOINT_TRAJECTORY,
                                                    qos.COMMAND)
        self.set_state = ros.node.create_client(SetJointState, names.SIM_SET_STATE)
        self.reset = ros.node.create_client(Trigger, names.SIM_RESET)

    def _on_status(self, msg: DiagnosticArray) -> None:
        self.status = status_values(msg)

    @property
    def q(self) -> np.ndarray:
        return np.array(self.states[-1].position)

    def stream(self, seconds: float, rate_hz: float, make) -> None:
        """Publish ``make()`` at ``rate_hz`` for ``seconds`` while spinning."""
        period = 1.0 / rate_hz
        for _ in range(int(seconds * rate_hz)):
            make()
            self.ros.spin_for(period)


@pytest.fixture
def sim(ros):
    proc = ros.start("sim_robot")
    client = SimClient(ros)
    assert ros.spin_until(lambda: len(client.states) > 5 or not proc.alive(), START_TIMEOUT_S), \
        proc.tail()
    ros.wait_for_service(client.set_state, proc)
    yield client
    assert proc.alive(), proc.tail()


def _set(sim: SimClient, q: np.ndarray) -> None:
    req = SetJointState.Request(state=JointState(name=list(default_model().joint_names),
                                                 position=q.tolist()))
    res = call_service(sim.ros.executor, sim.set_state, req, 5.0)
    assert res.success, res.message


def test_joint_states_contract(sim):
    msg = sim.states[-1]
    assert list(msg.name) == [f"joint_a{i}" for i in range(1, 7)]
    assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 6
    np.testing.assert_allclose(msg.position, [0, 0, 0, 0, math.pi / 2, 0], atol=1e-3)


def _to(q: np.ndarray, seconds: float = 1.0) -> JointTrajectory:
    return JointTrajectory(joint_names=list(default_model().joint_names), points=[
        JointTrajectoryPoint(positions=q.tolist(), time_from_start=Duration(
            sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9))))])


def test_status_counts_the_state_readers_its_writer_matched(sim):
    """``joint_states_subscribers``: the sim's side of each /joint_states match (no other
    node sees it), up with a new reader and down when it leaves."""
    def readers() -> int:
        return int(sim.status.get("joint_states_subscribers", "-1"))

    assert sim.ros.spin_until(lambda: readers() == 1, STATUS_TIMEOUT_S), sim.status
    second = sim.ros.node.create_subscription(JointState, names.JOINT_STATES,
                                              lambda _m: None, qos.STATE)
    assert sim.ros.spin_until(lambda: readers() == 2, STATUS_TIMEOUT_S), sim.status
    sim.ros.node.destroy_subscription(second)
    assert sim.ros.spin_until(lambda: readers() == 1, STATUS_TIMEOUT_S), sim.status


def test_position_mode_reaches_the_trajectory_target(sim):
    assert sim.ros.spin_until(lambda: sim.trajectory.get_subscription_count() > 0, 10.0)
    sim.trajectory.publish(_to(Q_TEST))
    assert sim.ros.spin_until(lambda: np.abs(sim.q - Q_TEST).max() < SETTLE_TOL_RAD, 10.0), sim.q


def test_torque_mode_gravity_hold_saturation_and_watchdog(sim):
    _set(sim, Q_TEST)
    dynamics = Dynamics()
    hold = Float64MultiArray(data=dynamics.gravity_torques(Q_TEST).tolist())
    sim.stream(1.0, 100.0, lambda: sim.effort.publish(hold))
    assert np.max(np.abs(sim.q - Q_TEST)) < HOLD_DRIFT_TOL_RAD
    too_much = dynamics.gravity_torques(sim.q) + np.array([5000.0, 0, 0, 0, 0, 0])
    sim.stream(0.2, 100.0, lambda: sim.effort.publish(Float64MultiArray(
        data=too_much.tolist())))
    efforts = np.array([m.effort for m in sim.states[-20:]])
    assert np.isclose(efforts[:, 0].max(), default_model().tau_max[0])
    n_before = len(sim.states)
    sim.ros.spin_for(1.0)
    v = np.array(sim.states[-1].velocity)
    assert len(sim.states) > n_before
    assert np.max(np.abs(v)) < 1e-2, v
    assert sim.ros.spin_until(lambda: sim.status.get("mode") == "hold", 3.0), sim.status


def test_bad_commands_are_rejected_and_never_reach_the_physics(sim):
    _set(sim, Q_TEST)
    sim.ros.spin_for(0.3)
    for bad in ([1.0] * 5, [float("nan")] * 6, [0.0, 0.0, float("inf"), 0.0, 0.0, 0.0]):
        sim.effort.publish(Float64MultiArray(data=bad))
    assert sim.ros.spin_until(lambda: sim.trajectory.get_subscription_count() > 0, 10.0)
    sim.trajectory.publish(JointTrajectory(joint_names=["joint_a1", "joint_x"], points=[
        JointTrajectoryPoint(positions=[0.0, 0.0], time_from_start=Duration(sec=1))]))
    sim.trajectory.publish(_to(Q_TEST + np.array([0.0, 20.0, 0, 0, 0, 0])))
    assert sim.ros.spin_until(lambda: sim.status.get("refused_trajectories") == "2", 5.0), \
        sim.status
    np.testing.assert_allclose(sim.q, Q_TEST, atol=SETTLE_TOL_RAD)
    sim.ros.spin_until(lambda: "mode" in sim.status, 3.0)
    assert sim.status.get("mode") == "hold"


def test_reset_and_set_state_service_errors(sim):
    bad = SetJointState.Request(state=JointState(position=[0.0, 0.0, 4.0, 0.0, 0.0, 0.0]))
    res = call_service(sim.ros.executor, sim.set_state, bad, 5.0)
    assert not res.success and "joint 3" in res.message
    res = call_service(sim.ros.executor, sim.reset, Trigger.Request(), 5.0)
    assert res.success
    sim.ros.spin_for(0.3)
    np.testing.assert_allclose(sim.q, [0, 0, 0, 0, math.pi / 2, 0], atol=SETTLE_TOL_RAD)


def test_lockstep_is_deterministic(ros):
    """The same effort commands into two lock-step sims give bit-identical states."""
    runs = []
    rng = np.random.default_rng(3)
    commands = [Dynamics().gravity_torques(np.array([0, 0, 0, 0, math.pi / 2, 0]))
                + rng.normal(0, 20, 6) for _ in range(50)]
    for _ in range(2):
        proc = ros.start("sim_robot", ros_args=["-p", "clock:=lockstep"])
        client = SimClient(ros)
        assert ros.spin_until(lambda: (client.effort.get_subscription_count() > 0 and
                                       ros.node.count_publishers(names.JOINT_STATES) > 0)
                              or not proc.alive(), START_TIMEOUT_S), proc.tail()
        ros.spin_for(0.5)
        client.states.clear()
        for tau in commands:
            n = len(client.states)
            client.effort.publish(Float64MultiArray(data=tau.tolist()))
            assert ros.spin_until(lambda: len(client.states) > n, 5.0)
        runs.append([tuple(m.position) + tuple(m.velocity) for m in client.states])
        proc.stop()
        ros.processes.remove(proc)
    assert len(runs[0]) == len(commands)
    assert runs[0] == runs[1]


#: Stops in test_a_stopped_sim_exits_cleanly: before the fix about every second stop of a
#: publishing sim printed the physics thread's "publisher's context is invalid" traceback.
CLEAN_STOPS = 4


def test_a_stopped_sim_exits_cleanly(ros):
    """SIGINT while the physics thread publishes: exit 0, no traceback in the log (rclpy
    shuts the context down before destroy_node stops the loop)."""
    for _ in range(CLEAN_STOPS):
        proc = ros.start("sim_robot")
        client = SimClient(ros)
        assert ros.spin_until(lambda: len(client.states) > 5 or not proc.alive(),
                              START_TIMEOUT_S), proc.tail()
        rc = proc.stop()
        ros.processes.remove(proc)
        log = proc.tail(200)
        assert rc == 0 and "Traceback" not in log, f"exit {rc}:\n{log}"


#: Stamps of consecutive /joint_states: one publish period apart (s), to this (s).
STAMP_TOL_S = 1e-6
PUBLISH_PERIOD_S = 0.004
STAMPED_STATES = 100


@pytest.mark.parametrize("wake_period", ["0.004", "0.008"])
def test_both_realtime_loops_publish_every_period_and_follow(ros, wake_period):
    """The C loop (``paced_run``, one publish period per wake-up: the default) and
    Python's own wake-up (two periods per wake-up): a /joint_states every publish
    period, each with its own stamp, none lost, and a trajectory followed to its end."""
    proc = ros.start("sim_robot", ros_args=["-p", f"wake_period:={wake_period}"])
    client = SimClient(ros)
    every: list[JointState] = []        # a reader as deep as sim_robot's writer: none lost
    ros.node.create_subscription(JointState, names.JOINT_STATES, every.append,
                                 qos.STATE_CONSUMER)
    assert ros.spin_until(lambda: len(every) > 5 or not proc.alive(),
                          START_TIMEOUT_S), proc.tail()
    first = len(every)
    assert ros.spin_until(lambda: len(every) > first + STAMPED_STATES, START_TIMEOUT_S)
    stamps = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9
                       for s in every[first:]])
    np.testing.assert_allclose(np.diff(stamps), PUBLISH_PERIOD_S, atol=STAMP_TOL_S)
    assert ros.spin_until(lambda: client.trajectory.get_subscription_count() > 0, 10.0)
    client.trajectory.publish(_to(Q_TEST))
    assert ros.spin_until(lambda: np.abs(client.q - Q_TEST).max() < SETTLE_TOL_RAD, 10.0), \
        client.q
    assert proc.alive(), proc.tail()
