"""Unit tests of the recorder's and player's pure parts (no DDS traffic)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from test_bag_writer import MS, T0_NS, joint_state
from tf2_msgs.msg import TFMessage

from kr6_bringup_scripts import player, recorder
from kr6_bringup_scripts.bag_writer import (TF_STATIC_QOS, BagWriter, OfferedQos, TopicSpec,
                                            serialize)
from kr6_bringup_scripts.recorder import (JointStateTf, RecorderError, TopicSelection,
                                          offered_qos, subscription_qos)
from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.ros.qos import LATCHED, RECORDER, RECORDER_DEPTH, STATE

POSE_TOL_M = 1e-9


def test_topic_selection():
    every = TopicSelection()
    assert every.matches("/joint_states") and not every.matches("/kr6/_action/status")
    assert TopicSelection(include_hidden=True).matches("/a/_hidden")
    listed = TopicSelection(("joint_states", "/tf"), regex=r"^/kr6/")
    assert listed.topics == ("/joint_states", "/tf")
    assert listed.matches("/joint_states") and listed.matches("/kr6/joint_setpoint")
    assert not listed.matches("/rosout")
    with pytest.raises(RecorderError):
        TopicSelection(regex="(")


def test_subscription_qos_adapts_to_publishers():
    assert subscription_qos([STATE]).durability == DurabilityPolicy.VOLATILE
    latched = subscription_qos([LATCHED])
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert latched.depth == RECORDER_DEPTH and latched.reliability == ReliabilityPolicy.RELIABLE
    mixed = subscription_qos([LATCHED, STATE])
    assert mixed.durability == DurabilityPolicy.VOLATILE
    best_effort = STATE.__class__(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert subscription_qos([STATE, best_effort]).reliability == ReliabilityPolicy.BEST_EFFORT
    # --best-effort: volatile topics best effort, latched ones still reliable
    assert subscription_qos([STATE]).reliability == ReliabilityPolicy.RELIABLE
    assert subscription_qos([STATE], True).reliability == ReliabilityPolicy.BEST_EFFORT
    assert subscription_qos([LATCHED], True).reliability == ReliabilityPolicy.RELIABLE
    assert RECORDER.durability == DurabilityPolicy.VOLATILE    # the shared profile untouched


def test_offered_and_replayed_qos():
    described = offered_qos(LATCHED)
    assert (described.history, described.depth, described.reliability,
            described.durability) == ("keep_last", 1, "reliable", "transient_local")
    qos = player.publisher_qos([described])
    assert (qos.durability, qos.depth) == (DurabilityPolicy.TRANSIENT_LOCAL, 1)
    remote = OfferedQos(history="unknown", depth=0, reliability="best_effort")
    qos = player.publisher_qos([remote])
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT and qos.depth == player.DEFAULT_DEPTH
    assert player.publisher_qos([TF_STATIC_QOS], latched_messages=3).depth == 3
    assert player.publisher_qos([]).history == HistoryPolicy.KEEP_LAST


def test_tf_from_joint_states_matches_dh_chain_and_is_throttled():
    model = default_model()
    tf = JointStateTf(model)
    rng = np.random.default_rng(7)
    static = deserialize_message(tf.static_message(T0_NS), TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == \
        [("link_6", "flange"), ("flange", "tool0")]
    flange = static.transforms[0].transform
    X_6F = _pose(flange)
    for k in range(5):
        q = rng.uniform(model.q_min, model.q_max)
        msg = JointState(name=list(reversed(model.joint_names)), position=list(q[::-1]))
        msg.header.stamp.sec = 100 + k        # 1 s apart: never throttled
        data = tf.from_joint_state(serialize(msg), 0)
        assert data is not None
        out = deserialize_message(data, TFMessage)
        assert len(serialize(out)) == len(data)   # exact CDR length, nothing after
        X_BF = np.eye(4)
        for t in out.transforms:
            X_BF = X_BF @ _pose(t.transform)
        assert np.allclose(X_BF @ X_6F, dh_chain(model, q)[5], atol=POSE_TOL_M)
        assert out.transforms[0].header.stamp.sec == 100 + k
    sent = [tf.from_joint_state(serialize(joint_state(k)), 0) for k in range(100)]
    assert sum(d is not None for d in sent) == 10             # 1 kHz in, 100 Hz out
    incomplete = JointState(name=["joint_a1"], position=[0.0])
    incomplete.header.stamp.sec = 10**6
    assert tf.from_joint_state(serialize(incomplete), 0) is None
    with pytest.raises(Exception):
        tf.from_joint_state(b"\x00\x01\x00\x00garbage-not-a-joint-state", 0)


def test_joint_state_parser_matches_rclpy():
    rng = np.random.default_rng(3)
    for k in range(50):
        n = int(rng.integers(0, 8))
        msg = JointState(name=[f"j{'x' * int(rng.integers(0, 9))}{i}" for i in range(n)],
                         position=rng.normal(size=int(rng.integers(0, 8))).tolist(),
                         velocity=rng.normal(size=2).tolist())
        msg.header.frame_id = "f" * int(rng.integers(0, 6))
        msg.header.stamp.sec = k
        _raw, names, positions = recorder.joint_state_positions(serialize(msg))
        assert names == list(msg.name) and list(positions) == list(msg.position)
    with pytest.raises((ValueError, UnicodeDecodeError, struct.error)):
        recorder.joint_state_positions(b"\x00\x01\x00\x00" + b"\xff" * 20)


def _pose(t) -> np.ndarray:
    x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
    X = np.eye(4)
    X[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    X[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return X


def test_player_scans_split_sets_and_sends_latched_once(tmp_path):
    writer = BagWriter(tmp_path / "run.mcap", split_duration_s=0.5)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    rd = writer.add_topic(TopicSpec("/robot_description", "std_msgs/msg/String",
                                    (TF_STATIC_QOS,)))
    writer.write(rd, serialize(String(data="v1")), T0_NS + 3)
    for k in range(1500):
        writer.write(js, serialize(joint_state(k)), T0_NS + k * MS)
    writer.write(rd, serialize(String(data="v2")), T0_NS + 1000 * MS + 5)
    files = [f.path for f in writer.close()]
    assert len(files) == 3
    contents = player.scan_bag(files)
    assert contents.start_ns == T0_NS and contents.end_ns == T0_NS + 1499 * MS
    assert contents.topics["/robot_description"].latched
    first = player.latched_first(contents, contents.start_ns)
    assert [(t, d) for t, d, _l, _p in first] == [("/robot_description",
                                                   serialize(String(data="v1")))]
    later = player.latched_first(contents, T0_NS + 1200 * MS)
    assert [deserialize_message(d, String).data for _t, d, _l, _p in later] == ["v2"]
    topics = [t for t, _d, _l, _p in player.bag_messages(files)]
    assert topics.count("/joint_states") == 1500
    assert topics.count("/robot_description") == 4        # 2 + repeats in splits 1 and 2


def test_command_lines():
    opts = recorder.parse_args(["run", "--topics", "/a", "b", "--split-size", "2.5",
                                "--no-tf", "--compression", "lz4"])
    assert opts.topics == ["/a", "b"] and opts.split_size == 2.5 and opts.no_tf
    assert recorder.main(["run.mcap", "--regex", "("]) == 1
    opts = player.parse_args(["run.mcap", "--rate", "2", "--clock", "--loop"])
    assert opts.rate == 2.0 and opts.clock == 100.0 and opts.loop
    assert player.parse_args(["x", "--clock", "50"]).clock == 50.0
    assert player.main(["/nonexistent/bag.mcap"]) == 1
