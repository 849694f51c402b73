"""System test: a recorded /kr6/effort_command replayed into a fresh lock-step sim_robot
reproduces the recorded /joint_states (bit for bit)."""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from kr6_description.ros import names, qos
from kr6_description.ros.client import subscribers_matched
from kr6_description.ros.conversions import status_values
from kr6_dynamics.dynamics import Dynamics

COMMANDS = 200
#: The topics as the recorder and the bag name them.
EFFORT_COMMAND, JOINT_STATES = (names.resolve(n) for n in (names.EFFORT_COMMAND,
                                                             names.JOINT_STATES))
START_TIMEOUT_S = 30.0
REPLAY_TIMEOUT_S = 60.0
Q_START = np.array([0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0])


def _wait_sim(ros, proc, pub=None, readers: int = 1) -> list[JointState]:
    """Wait until the lock-step sim is up, then subscribe to its /joint_states and wait
    until the endpoints are matched: ours to the sim's state publisher, the command
    publisher (if any) to the sim's command subscription, and the sim's state publisher
    to ``readers`` subscriptions (ours, a recorder's).

    Up = its first /kr6/sim/status (a timer of its executor, so its constructor, which
    publishes the start state, has finished): a subscription created later never gets
    that start state, which is no reply to a command. The sim's side of the state match
    is seen nowhere but in its status (``joint_states_subscribers``): a state written
    before the sim's writer has matched a reader never reaches that reader, although the
    reader may already count the writer as matched.
    """
    status: list[dict[str, str]] = []
    status_sub = ros.node.create_subscription(
        DiagnosticArray, names.SIM_STATUS,
        lambda m: status.append(status_values(m)), qos.STATE)
    assert ros.spin_until(lambda: bool(status) or not proc.alive(), START_TIMEOUT_S) and \
        proc.alive(), proc.tail()
    states: list[JointState] = []
    # Deep queue: a replay that falls behind (host stall) catches up in a burst.
    sub = ros.node.create_subscription(JointState, names.JOINT_STATES, states.append,
                                       qos.RECORDER)
    assert ros.spin_until(lambda: sub.get_publisher_count() > 0 and
                          (pub is None or subscribers_matched(ros.node, pub)) and
                          int(status[-1]["joint_states_subscribers"]) >= readers or
                          not proc.alive(), START_TIMEOUT_S) and proc.alive(), \
        f"{status[-1]}\n{proc.tail()}"
    ros.node.destroy_subscription(status_sub)
    return states


def test_replayed_effort_commands_reproduce_the_joint_states(ros, tmp_path):
    bag = tmp_path / "lockstep.mcap"
    sim = ros.start("sim_robot", ros_args=["-p", "clock:=lockstep"])
    recorder = ros.start("kr6_record", args=[str(bag), "--topics", EFFORT_COMMAND,
                                              JOINT_STATES])
    recorder.wait_for_log("recording to", timeout_s=START_TIMEOUT_S)
    pub = ros.node.create_publisher(Float64MultiArray, names.EFFORT_COMMAND, qos.COMMAND)
    states = _wait_sim(ros, sim, pub, readers=2)
    # the recorder too must have matched the command publisher and the sim's states (its
    # own side of the match: a reader drops what comes before it knows the writer)
    assert ros.spin_until(lambda: subscribers_matched(ros.node, pub, at_least=2) and all(
        f"{topic}: 1 publisher(s) matched" in recorder.tail(50)
        for topic in (EFFORT_COMMAND, JOINT_STATES)), START_TIMEOUT_S), \
        recorder.tail()
    rng = np.random.default_rng(42)
    g = Dynamics().gravity_torques(Q_START)
    for _ in range(COMMANDS):
        n = len(states)
        pub.publish(Float64MultiArray(data=(g + rng.normal(0.0, 30.0, 6)).tolist()))
        assert ros.spin_until(lambda: len(states) > n, 5.0), sim.tail()
    ros.spin_for(1.0)
    recorder.stop()
    sim.stop()
    original = [(tuple(m.position), tuple(m.velocity), tuple(m.effort)) for m in states]

    with open(bag, "rb") as stream:
        decoded = [(channel.topic, msg) for _s, channel, _m, msg in make_reader(
            stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    recorded = [msg for topic, msg in decoded if topic == JOINT_STATES]
    commands = [msg for topic, msg in decoded if topic == EFFORT_COMMAND]
    assert len(commands) == COMMANDS
    recorded_states = [(tuple(m.position), tuple(m.velocity), tuple(m.effort))
                       for m in recorded][-COMMANDS:]
    assert recorded_states == original

    fresh = ros.start("sim_robot", ros_args=["-p", "clock:=lockstep"])
    replayed = _wait_sim(ros, fresh)
    # the player waits itself until the sim's command subscription is matched
    player = ros.start("kr6_replay", args=[str(bag), "--topics", EFFORT_COMMAND])
    assert ros.spin_until(lambda: len(replayed) >= COMMANDS or not fresh.alive(),
                          REPLAY_TIMEOUT_S), player.tail() + fresh.tail()
    ros.spin_for(0.5)
    again = [(tuple(m.position), tuple(m.velocity), tuple(m.effort)) for m in replayed]
    assert again == original


def test_lockstep_takes_a_burst_of_commands_whole(ros):
    """A replay that catches up after a host stall sends its commands back to back: a
    lock-step sim must step once per command, none overwritten in its queue."""
    burst = 300
    sim = ros.start("sim_robot", ros_args=["-p", "clock:=lockstep"])
    pub = ros.node.create_publisher(Float64MultiArray, names.EFFORT_COMMAND,
                                    qos.LOCKSTEP_COMMAND)
    states = _wait_sim(ros, sim, pub)
    g = Dynamics().gravity_torques(Q_START).tolist()
    for _ in range(burst):
        pub.publish(Float64MultiArray(data=g))
    assert ros.spin_until(lambda: len(states) >= burst or not sim.alive(), REPLAY_TIMEOUT_S), \
        f"{len(states)} of {burst} steps\n{sim.tail()}"
    ros.spin_for(0.5)
    assert len(states) == burst
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in states]
    assert stamps == sorted(stamps) and len(set(stamps)) == burst
