"""Unit tests of the recorder's and player's pure parts (no DDS traffic)."""

from __future__ import annotations


import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from test_bag_writer import MS, T0_NS, joint_state

from kr6_bringup_scripts.bag import player, recorder
from kr6_bringup_scripts.bag.cdr import serialize
from kr6_bringup_scripts.bag.metadata import TF_STATIC_QOS, OfferedQos, TopicSpec
from kr6_bringup_scripts.bag.recorder import (RecorderError, TopicSelection, offered_qos,
                                              subscription_qos)
from kr6_bringup_scripts.bag.writer import BagWriter
from kr6_description.ros import names
from kr6_description.ros.qos import LATCHED, RECORDER, RECORDER_DEPTH, STATE, TOPIC_QOS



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


def test_contract_topics_have_a_type_and_a_profile():
    assert set(names.TOPIC_TYPES) == set(TOPIC_QOS)
    for type_name in names.TOPIC_TYPES.values():
        assert recorder.message_class(type_name).__name__ == type_name.rsplit("/", 1)[1]
    assert set(names.ROBOT_COMMANDS) <= set(names.TOPIC_TYPES)
    assert TOPIC_QOS[names.ROBOT_DESCRIPTION].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert TOPIC_QOS[names.TF_STATIC].durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_a_subscription_suits_publishers_by_request_and_offer():
    best_effort = STATE.__class__(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert recorder._suits(subscription_qos([STATE]), [STATE, LATCHED])
    assert not recorder._suits(subscription_qos([STATE]), [best_effort])
    assert recorder._suits(subscription_qos([best_effort]), [STATE])
    assert not recorder._suits(subscription_qos([LATCHED]), [STATE])
    assert recorder._suits(subscription_qos([LATCHED]), [LATCHED])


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
                                "--compression", "lz4"])
    assert opts.topics == ["/a", "b"] and opts.split_size == 2.5
    assert recorder.main(["run.mcap", "--regex", "("]) == 1
    opts = player.parse_args(["run.mcap", "--rate", "2", "--clock", "--loop"])
    assert opts.rate == 2.0 and opts.clock == 100.0 and opts.loop
    assert player.parse_args(["x", "--clock", "50"]).clock == 50.0
    assert player.main(["/nonexistent/bag.mcap"]) == 1
