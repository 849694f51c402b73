"""System tests: robot_state_publisher as its own process, /robot_description,
/tf_static and /tf received over DDS, checked against the kinematics core's FK."""

from __future__ import annotations

import re
import time

import numpy as np
import pinocchio as pin
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.poses import pose_from_position_quaternion
from kr6_description.ros import names, qos
from kr6_kinematics.kinematics import Kinematics
from kr6_system_tests.harness import subscribes

RECEIVE_TIMEOUT_S = 20.0
FRAME_TOL = 1e-12
SEED = 11
SENT = 500
#: Joint states sent before anyone subscribes to /tf, and after.
UNHEARD = 50
LATE_SENT = 100
SIM_RUN_S = 3.0
#: /tf messages received before a run's window opens (0.2 s of a 250 Hz sim).
STEADY_TF = 50
TOOL = "milling_spindle"


def _stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def _pose(t) -> np.ndarray:
    r, p = t.rotation, t.translation
    return pose_from_position_quaternion(np.array([p.x, p.y, p.z]),
                                         np.array([r.x, r.y, r.z, r.w]))


class TfListener:
    """/tf_static and /tf of the test node: frames by child, /tf messages by stamp."""

    def __init__(self, ros, prefix: str = "") -> None:
        self.prefix = prefix
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.tf: dict[int, TFMessage] = {}
        self.tf_count = 0
        self.tf_sub = ros.node.create_subscription(TFMessage, names.TF, self._on_tf, qos.TF)
        ros.node.create_subscription(TFMessage, names.TF_STATIC, self._on_static,
                                     qos.TF_STATIC_LISTENER)

    def _on_static(self, msg: TFMessage) -> None:
        self.static.update({t.child_frame_id: (t.header.frame_id, _pose(t.transform))
                            for t in msg.transforms})

    def _on_tf(self, msg: TFMessage) -> None:
        self.tf_count += 1
        stamps = {_stamp_ns(t.header) for t in msg.transforms}
        assert len(stamps) == 1, "one stamp per /tf message"
        self.tf[stamps.pop()] = msg

    def pose(self, stamp_ns: int, frame: str) -> np.ndarray:
        """X_B<frame> composed from the /tf of that stamp and /tf_static."""
        tree = {**self.static, **{t.child_frame_id: (t.header.frame_id, _pose(t.transform))
                                  for t in self.tf[stamp_ns].transforms}}
        X, frame = np.eye(4), self.prefix + frame
        while frame != self.prefix + "base_link":
            parent, X_pc = tree[frame]
            X, frame = X_pc @ X, parent
        return X


def _check_fk(tf: TfListener, stamp_ns: int, q: np.ndarray) -> None:
    model = default_model()
    np.testing.assert_allclose(tf.pose(stamp_ns, "tool0"),
                               Kinematics(tool=TOOL).forward_kinematics(q), atol=FRAME_TOL)
    np.testing.assert_allclose(tf.pose(stamp_ns, "flange"), dh_chain(model, q)[5],
                               atol=FRAME_TOL)
    for tool in model.tools:
        np.testing.assert_allclose(tf.pose(stamp_ns, tool),
                                   Kinematics(tool=tool).forward_kinematics(q),
                                   atol=FRAME_TOL)


def test_urdf_over_dds_loads_into_pinocchio_and_matches_dh(ros):
    proc = ros.start("robot_state_publisher", ros_args=["-p", f"tool:={TOOL}"])
    received: list[str] = []
    ros.node.create_subscription(String, names.ROBOT_DESCRIPTION,
                                 lambda msg: received.append(msg.data), qos.LATCHED)
    assert ros.spin_until(lambda: bool(received) or not proc.alive(), RECEIVE_TIMEOUT_S), \
        proc.tail()
    assert received, proc.tail()
    pin_model = pin.buildModelFromXML(received[0])
    data = pin_model.createData()
    model = default_model()
    rng = np.random.default_rng(SEED)
    for q in rng.uniform(model.q_min, model.q_max, size=(100, 6)):
        pin.framesForwardKinematics(pin_model, data, q)
        X_BF = dh_chain(model, q)[5]
        np.testing.assert_allclose(data.oMf[pin_model.getFrameId("flange")].homogeneous,
                                   X_BF, atol=FRAME_TOL)
        np.testing.assert_allclose(data.oMf[pin_model.getFrameId("tool0")].homogeneous,
                                   X_BF @ model.tool(TOOL).X_FT, atol=FRAME_TOL)
    assert proc.alive()


def test_every_joint_state_gets_its_tf_equal_to_fk(ros):
    """An outside publisher's joint states (names shuffled): one /tf each, same stamp,
    composed with /tf_static equal to FK of tool0, the flange and every tool."""
    model = default_model()
    proc = ros.start("robot_state_publisher",
                     ros_args=["-p", f"tool:={TOOL}", "-p", "frame_prefix:=left/"])
    tf = TfListener(ros, prefix="left/")
    pub = ros.node.create_publisher(JointState, names.JOINT_STATES, qos.STATE_CONSUMER)
    expected_static = {f"left/{n}" for n in (model.flange_frame, model.tool_frame,
                                             *model.tools)}
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0 and
                          tf.tf_sub.get_publisher_count() > 0 and
                          set(tf.static) == expected_static or not proc.alive(),
                          RECEIVE_TIMEOUT_S), f"{set(tf.static)}\n{proc.tail()}"
    rng = np.random.default_rng(SEED)
    sent: dict[int, np.ndarray] = {}
    order = list(model.joint_names)
    for k in range(SENT):
        q = rng.uniform(model.q_min, model.q_max)
        rng.shuffle(order)
        msg = JointState(name=list(order),
                         position=[float(q[model.joint_names.index(n)]) for n in order])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + k // 250, (k % 250) * 4_000_000
        sent[_stamp_ns(msg.header)] = q
        pub.publish(msg)
        ros.spin_for(0.002)
    assert ros.spin_until(lambda: len(tf.tf) >= SENT or not proc.alive(), RECEIVE_TIMEOUT_S), \
        f"{len(tf.tf)} of {SENT} /tf\n{proc.tail()}"
    ros.spin_for(0.2)
    assert set(tf.tf) == set(sent) and tf.tf_count == SENT
    for stamp, q in sent.items():
        assert [(t.header.frame_id, t.child_frame_id) for t in tf.tf[stamp].transforms] == \
            [(f"left/{p}", f"left/{c}") for p, c in
             zip((model.base_frame, *model.link_names[:5]), model.link_names)]
        _check_fk(tf, stamp, q)


def test_sim_robot_run_has_a_tf_per_joint_state(ros):
    """sim_robot at 250 Hz: every /joint_states message received in the run has its /tf,
    equal to FK of that state."""
    sim = ros.start("sim_robot")
    proc = ros.start("robot_state_publisher", ros_args=["-p", f"tool:={TOOL}"])
    tf = TfListener(ros)
    states: list[JointState] = []
    js_sub = ros.node.create_subscription(JointState, names.JOINT_STATES, states.append,
                                          qos.STATE_CONSUMER)
    # The run counts from robot_state_publisher's first state on: this test's reader may
    # lag behind it (under a CPU hog its first states of a run were ones robot_state_
    # publisher's new subscription never had: 6 of 762, 1 run in 8), so the window
    # opens once it has been reading a while and keeps the states from its first /tf on.
    assert ros.spin_until(lambda: bool(states) and len(tf.tf) >= STEADY_TF and
                          len(tf.static) >= 3 or not (proc.alive() and sim.alive()),
                          RECEIVE_TIMEOUT_S), proc.tail() + sim.tail()
    assert js_sub.get_publisher_count() == 1
    first_tf = min(tf.tf)
    states.clear()
    ros.spin_for(SIM_RUN_S)
    run = [m for m in states if _stamp_ns(m.header) >= first_tf]
    stamps = [_stamp_ns(m.header) for m in run]
    ros.spin_until(lambda: all(s in tf.tf for s in stamps), RECEIVE_TIMEOUT_S)
    assert len(run) >= 0.5 * SIM_RUN_S * 250
    missing = [k for k, m in enumerate(run) if _stamp_ns(m.header) not in tf.tf]
    assert not missing, (f"{len(missing)} of {len(run)} /joint_states without /tf, "
                         f"indices {missing[:3]} .. {missing[-3:]}; "
                         f"{proc.tail()}{sim.tail()}")
    model = default_model()
    for msg in run[::10]:
        q = np.array([msg.position[list(msg.name).index(n)] for n in model.joint_names])
        _check_fk(tf, _stamp_ns(msg.header), q)


def _stamped_state(k: int, q: np.ndarray) -> JointState:
    """The k-th joint state of a 250 Hz stream (stamps from 2000 s)."""
    msg = JointState(name=list(default_model().joint_names), position=q.tolist())
    msg.header.stamp.sec, msg.header.stamp.nanosec = 2000 + k // 250, (k % 250) * 4_000_000
    return msg


def _tf_from_every_state(ros, proc, pub, tf: TfListener, first: int, rng) -> int:
    """Publish joint states from stamp number ``first`` on until ``tf`` has the /tf of
    one (both sides matched), then LATE_SENT more, each of which must get its /tf, equal
    to FK; returns the next stamp number."""
    model = default_model()
    k = first
    deadline = time.monotonic() + RECEIVE_TIMEOUT_S
    while not tf.tf:                       # until the reader has matched on both sides
        assert time.monotonic() < deadline and proc.alive(), f"no /tf\n{proc.tail()}"
        pub.publish(_stamped_state(k, np.zeros(6)))
        k += 1
        ros.spin_until(lambda: bool(tf.tf), 0.05)
    sent: dict[int, np.ndarray] = {}
    for _ in range(LATE_SENT):
        q = rng.uniform(model.q_min, model.q_max)
        msg = _stamped_state(k, q)
        k += 1
        sent[_stamp_ns(msg.header)] = q
        pub.publish(msg)
        ros.spin_for(0.002)
    assert ros.spin_until(lambda: set(sent) <= set(tf.tf) or not proc.alive(),
                          RECEIVE_TIMEOUT_S), \
        f"{len(set(sent) - set(tf.tf))} of {len(sent)} without /tf\n{proc.tail()}"
    for stamp, q in sent.items():
        _check_fk(tf, stamp, q)
    return k


def _subscribes_joint_states(ros) -> bool:
    """robot_state_publisher subscribes to /joint_states (by the graph)."""
    return subscribes(ros.node, "robot_state_publisher", names.JOINT_STATES)


def test_joint_states_are_read_only_while_tf_has_a_reader(ros):
    """/tf is volatile: while no reader matches it, robot_state_publisher does not even
    subscribe to /joint_states (nobody can tell; holding still with nobody watching costs
    it nothing); a reader that comes late gets a /tf for every joint state from its
    match on, equal to FK; when the last reader goes the subscription goes, and the
    next reader brings it back."""
    proc = ros.start("robot_state_publisher", ros_args=["-p", f"tool:={TOOL}"])
    pub = ros.node.create_publisher(JointState, names.JOINT_STATES, qos.STATE_CONSUMER)
    static: list[TFMessage] = []
    ros.node.create_subscription(TFMessage, names.TF_STATIC, static.append, qos.TF_STATIC_LISTENER)
    # Up and discovered: its latched /tf_static received, its /tf writer in the graph
    # (announced with every endpoint it has, a /joint_states reader included).
    assert ros.spin_until(lambda: bool(static) and ros.node.count_publishers(names.TF) == 1
                          and "robot_state_publisher" in ros.node.get_node_names()
                          or not proc.alive(), RECEIVE_TIMEOUT_S), proc.tail()
    for k in range(UNHEARD):
        pub.publish(_stamped_state(k, np.zeros(6)))
        ros.spin_for(0.002)
    assert pub.get_subscription_count() == 0 and not _subscribes_joint_states(ros)
    rng = np.random.default_rng(SEED)
    tf = TfListener(ros)
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1 or not proc.alive(),
                          RECEIVE_TIMEOUT_S), proc.tail()
    k = _tf_from_every_state(ros, proc, pub, tf, UNHEARD, rng)
    received = tf.tf_count
    ros.node.destroy_subscription(tf.tf_sub)
    assert ros.spin_until(lambda: pub.get_subscription_count() == 0 or not proc.alive(),
                          RECEIVE_TIMEOUT_S), "still subscribed without a /tf reader"
    assert ros.spin_until(lambda: not _subscribes_joint_states(ros), RECEIVE_TIMEOUT_S)
    again = TfListener(ros)
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1 or not proc.alive(),
                          RECEIVE_TIMEOUT_S), proc.tail()
    _tf_from_every_state(ros, proc, pub, again, k, rng)
    assert proc.stop() == 0, proc.tail()
    counts = re.search(r"(\d+) /tf messages \((\d+) by the C relay\); not published: (\d+) "
                       r"while no one subscribed.*subscribed to /joint_states (\d+) time",
                       proc.tail())
    assert counts, proc.tail()
    assert int(counts.group(1)) == received + again.tf_count, (counts.groups(), received,
                                                               again.tf_count)
    assert int(counts.group(4)) == 2, counts.groups()
    assert int(counts.group(2)) > 0, counts.groups()       # the C relay published most


def test_a_bad_parameter_stops_the_node_with_a_reason(ros):
    proc = ros.start("robot_state_publisher", ros_args=["-p", "publish_frequency:=0.0"])
    assert proc.wait_exit(RECEIVE_TIMEOUT_S) == 2
    assert "publish_frequency" in proc.tail()
