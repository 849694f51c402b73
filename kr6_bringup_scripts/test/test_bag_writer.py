"""Unit tests of the bag-writing core: files read back by mcap(+mcap_ros2) and rosbags."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, TransformStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.bag.cdr import cdr_length, header_stamp_ns, serialize
from kr6_bringup_scripts.bag.definitions import SEPARATOR, MessageDefinitions, msg_dependencies
from kr6_bringup_scripts.bag.metadata import (TF_STATIC_QOS, BagError, OfferedQos, TopicSpec,
                                              parse_qos_profiles, qos_profiles_yaml)
from kr6_bringup_scripts.bag.writer import BagWriter, GapDetector
from kr6_interfaces.msg import MotionSegment

T0_NS = 1_700_000_000_000_000_000
MS = 1_000_000
STREAM_QOS = OfferedQos(history="unknown", depth=0)
MIN_WRITER_RATE = 5_000          # msg/s; measured ~70k-140k on the 2-core VM


def joint_state(k: int) -> JointState:
    msg = JointState(name=[f"joint_a{i}" for i in range(1, 7)],
                     position=[math.sin(0.01 * k + i) for i in range(6)],
                     velocity=[0.1 * i for i in range(6)])
    msg.header.stamp = Time(sec=(T0_NS + k * MS) // 10**9,
                            nanosec=(T0_NS + k * MS) % 10**9)
    return msg


def segment(k: int) -> MotionSegment:
    msg = MotionSegment(type=MotionSegment.LIN, joint_target=[0.1 * k, 0.2],
                        velocity_scaling=0.5, blend_radius=0.01 * k)
    msg.pose.position.x = 0.5 + k
    msg.pose.orientation.w = 1.0
    msg.via = Pose()
    return msg


def transforms(k: int) -> TFMessage:
    t = TransformStamped(child_frame_id="link_1")
    t.header.frame_id = "base_link"
    t.transform.translation.z = 0.4 + k
    t.transform.rotation.w = 1.0
    return TFMessage(transforms=[t, t])


def write_sample_bag(path: Path, n: int = 300) -> tuple[list, BagWriter]:
    """A bag with JointState (1 kHz), a latched String, MotionSegment and TFMessage;
    written deliberately out of log_time order. Returns [(topic, msg, log_time)]."""
    writer = BagWriter(path, chunk_size=16 * 1024)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState",
                                    (STREAM_QOS,)))
    rd = writer.add_topic(TopicSpec("/robot_description", "std_msgs/msg/String",
                                    (TF_STATIC_QOS,)))
    seg = writer.add_topic(TopicSpec("/kr6/segment", "kr6_interfaces/msg/MotionSegment"))
    tf = writer.add_topic(TopicSpec("/tf", "tf2_msgs/TFMessage"))
    sent = [("/robot_description", String(data="<robot name='kr6_2'/>"), T0_NS + 5 * MS + 1)]
    sent += [("/joint_states", joint_state(k), T0_NS + k * MS) for k in range(n)]
    sent += [("/kr6/segment", segment(k), T0_NS + k * 50 * MS + 7) for k in range(n // 50)]
    sent += [("/tf", transforms(k), T0_NS + k * 10 * MS + 3) for k in range(n // 10)]
    ids = {"/joint_states": js, "/robot_description": rd, "/kr6/segment": seg, "/tf": tf}
    for topic, msg, log_time in reversed(sent):       # newest first: the writer sorts
        writer.write(ids[topic], serialize(msg), log_time, log_time - 1000)
    writer.close()
    return sorted(sent, key=lambda s: s[2]), writer


def test_file_reads_back_with_mcap_and_mcap_ros2(tmp_path):
    sent, writer = write_sample_bag(tmp_path / "bag.mcap")
    assert writer.paths == [tmp_path / "bag.mcap"]
    with open(tmp_path / "bag.mcap", "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()], validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2" and header.library.startswith("kr6_record")
        assert summary is not None and summary.statistics.message_count == len(sent)
        assert summary.chunk_indexes and all(c.compression == "zstd"
                                             for c in summary.chunk_indexes)
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg" and schema.data
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            parse_qos_profiles(channel.metadata["offered_qos_profiles"])
        latched = next(c for c in summary.channels.values() if c.topic == "/robot_description")
        assert parse_qos_profiles(latched.metadata["offered_qos_profiles"]) == [TF_STATIC_QOS]
        assert any(m.name == "rosbag2" and "serialized_metadata" in m.metadata
                   for m in reader.iter_metadata())
        got = [(c.topic, decoded, m.log_time, m.publish_time)
               for _s, c, m, decoded in reader.iter_decoded_messages(log_time_order=False)]
    assert [(t, lt) for t, _m, lt, _p in got] == [(t, lt) for t, _m, lt in sent], \
        "file order must be log_time order"
    assert all(p == lt - 1000 for _t, _m, lt, p in got)
    for (topic, msg, _lt), (_t, decoded, _l, _p) in zip(sent, got):
        if topic == "/joint_states":
            assert list(decoded.position) == list(msg.position)
            assert decoded.header.stamp.nanosec == msg.header.stamp.nanosec
        elif topic == "/kr6/segment":
            assert decoded.pose.position.x == msg.pose.position.x
            assert list(decoded.joint_target) == list(msg.joint_target)
        elif topic == "/tf":
            assert decoded.transforms[1].transform.translation.z == \
                msg.transforms[1].transform.translation.z
        else:
            assert decoded.data == msg.data


def test_file_reads_back_with_rosbags_and_rclpy(tmp_path):
    sent, _writer = write_sample_bag(tmp_path / "bag.mcap")
    bag_tools.reindex(tmp_path)
    types = {"/joint_states": JointState, "/robot_description": String,
             "/kr6/segment": MotionSegment, "/tf": TFMessage}
    with AnyReader([tmp_path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        got = []
        for connection, log_time, raw in reader.messages():
            decoded = reader.deserialize(raw, connection.msgtype)   # strict about the size
            got.append((connection.topic, decoded, log_time, raw))
    assert counts == {t: sum(1 for s in sent if s[0] == t) for t in types}
    assert [(t, lt) for t, _d, lt, _r in got] == [(t, lt) for t, _m, lt in sent]
    for (topic, msg, _lt), (_t, decoded, _l, raw) in zip(sent, got):
        assert deserialize_message(bytes(raw), types[topic]) == msg
        if topic == "/joint_states":
            assert list(decoded.position) == list(msg.position)


def test_schema_text_has_nested_definitions_depth_first_in_sorted_order():
    definitions = MessageDefinitions()
    text = definitions.get("tf2_msgs/msg/TFMessage").text
    sections = text.split(f"\n{SEPARATOR}\n")
    names = ["tf2_msgs/TFMessage"] + [s.split("\n", 1)[0].removeprefix("MSG: ")
                                      for s in sections[1:]]
    assert names == ["tf2_msgs/TFMessage", "geometry_msgs/TransformStamped",
                     "geometry_msgs/Transform", "geometry_msgs/Quaternion",
                     "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]
    assert sections[0] == definitions.msg_text("tf2_msgs/msg/TFMessage")
    for name, section in zip(names[1:], sections[1:]):
        assert section == f"MSG: {name}\n" + definitions.msg_text(name)
    assert definitions.get("sensor_msgs/JointState").type_hash.startswith("RIHS01_")
    assert msg_dependencies("Header h # c\nint32 X=1\nfoo/Bar[] b\nstring<=5 s\n", "std_msgs") \
        == ["foo/Bar", "std_msgs/Header"]


def test_serialize_is_exact_cdr_length():
    for msg in (joint_state(3), JointState(), String(data="abc"), transforms(1), segment(2)):
        data = serialize(msg)
        assert len(data) == cdr_length(msg)
        assert deserialize_message(data, type(msg)) == msg


def test_split_by_duration_repeats_latched_topics(tmp_path):
    writer = BagWriter(tmp_path / "run.mcap", split_duration_s=1.0)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    rd = writer.add_topic(TopicSpec("/robot_description", "std_msgs/msg/String",
                                    (TF_STATIC_QOS,)))
    writer.write(rd, serialize(String(data="urdf")), T0_NS)
    n = 3500
    for k in range(n):
        writer.write(js, serialize(joint_state(k)), T0_NS + k * MS + 1)
        writer.tick(T0_NS + k * MS + 200 * MS)
    files = [f.path for f in writer.close()]
    assert [p.name for p in files] == [f"run_{i}.mcap" for i in range(4)]
    assert bag_tools.find_bag_files(tmp_path / "run.mcap") == files
    assert bag_tools.find_bag_files(tmp_path) == files
    stamps = []
    for path in files:
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()],
                                 validate_crcs=True)
            assert reader.get_summary() is not None
            topics = [(c.topic, d) for _s, c, _m, d in reader.iter_decoded_messages()]
        assert topics[0] == ("/robot_description", topics[0][1]) and topics[0][1].data == "urdf"
        stamps += [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec
                   for t, d in topics if t == "/joint_states"]
    assert stamps == [T0_NS + k * MS for k in range(n)]
    info = bag_tools.bag_info(tmp_path / "run.mcap")
    assert info.topics["/joint_states"].count == n and not info.unfinished


def test_split_by_size(tmp_path):
    split = 60_000
    writer = BagWriter(tmp_path / "big", split_size_bytes=split, chunk_size=8 * 1024,
                       compression="none")
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    n = 1500
    for k in range(n):
        writer.write(js, serialize(joint_state(k)), T0_NS + k * MS)
    files = [f.path for f in writer.close()]
    assert len(files) >= 3 and files[0].name == "big_0.mcap"
    total = 0
    for path in files:
        assert path.stat().st_size < split + 16 * 1024
        with open(path, "rb") as handle:
            total += make_reader(handle, validate_crcs=True).get_summary() \
                .statistics.message_count
    assert total == n


def test_chunks_close_by_time_so_an_unclosed_file_streams_back(tmp_path):
    """Crash safety without DDS: copy the file while the writer is still open."""
    path = tmp_path / "live.mcap"
    writer = BagWriter(path, chunk_interval_s=0.5, reorder_window_s=0.1)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    now = T0_NS
    for k in range(3000):                       # 3 s at 1 kHz, ticked every 10 ms
        now = T0_NS + k * MS
        writer.write(js, serialize(joint_state(k)), now)
        if k % 10 == 0:
            writer.tick(now)
    snapshot = tmp_path / "killed.mcap"
    snapshot.write_bytes(path.read_bytes())     # what a SIGKILL would leave
    writer.close()
    scan = bag_tools.StreamScan(snapshot)
    log_times = [m.log_time for m in bag_tools.stream_records(snapshot, scan)]
    assert not scan.complete and bag_tools.read_summary(snapshot) is None
    assert log_times == [T0_NS + k * MS for k in range(len(log_times))]
    assert log_times[-1] >= now - 700 * MS      # window 0.1 s + chunk interval 0.5 s
    result = bag_tools.recover(snapshot)
    assert result.messages == len(log_times) and not result.source_complete
    with open(result.output, "rb") as handle:
        summary = make_reader(handle, validate_crcs=True).get_summary()
    assert summary.statistics.message_count == len(log_times)


def test_unknown_type_and_closed_writer(tmp_path):
    writer = BagWriter(tmp_path / "x.mcap")
    topic = writer.add_topic(TopicSpec("/weird", "no_such_msgs/msg/Thing"))
    writer.write(topic, b"\x00\x01\x00\x00\x01\x02\x03\x04", T0_NS)
    with pytest.raises(BagError):
        writer.add_topic(TopicSpec("/weird", "std_msgs/msg/String"))
    writer.close()
    with pytest.raises(BagError):
        writer.write(topic, b"", T0_NS)
    info = bag_tools.bag_info(tmp_path / "x.mcap")
    assert info.topics["/weird"].count == 1
    with pytest.raises(BagError):
        BagWriter(tmp_path / "y.mcap", compression="brotli")


def test_qos_yaml_round_trip_and_metadata_version_8():
    profiles = [OfferedQos(), TF_STATIC_QOS, OfferedQos(reliability="best_effort", depth=7,
                                                        deadline_ns=1_500_000_000)]
    text = qos_profiles_yaml(profiles)
    assert text.startswith("- history: keep_last\n  depth: 0\n  reliability: reliable\n")
    assert "    sec: 9223372036\n    nsec: 854775807" in text
    assert parse_qos_profiles(text) == profiles
    assert qos_profiles_yaml([]) == "[]" and parse_qos_profiles("[]") == []
    v8 = ("- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  deadline:\n"
          "    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 0\n    nsec: 0\n"
          "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
          "  avoid_ros_namespace_conventions: false")
    (old,) = parse_qos_profiles(v8)
    assert (old.history, old.reliability, old.durability) == ("keep_last", "reliable",
                                                              "transient_local")
    assert old.deadline_ns == OfferedQos().deadline_ns and old.lifespan_ns == 0
    with pytest.raises(BagError):
        parse_qos_profiles("{not: [a list")


def test_gap_detector_counts_sequence_and_stamp_gaps():
    gaps = GapDetector()
    stamps = [k * MS for k in range(100) if k not in (50, 51, 70)]
    for seq, stamp in enumerate(stamps, start=1):
        gaps.observe(seq if seq < 60 else seq + 5, stamp)
    assert gaps.lost == 5 and gaps.stamp_gaps == 3
    last = GapDetector()
    for seq in (1, 2, 3, 7):
        last.observe(seq, None)
    assert last.lost == 3               # a gap before the last message counts too
    multi = GapDetector()
    for seq in (1, 5, 2, 9):
        multi.observe(seq, None, single_publisher=False)
    assert multi.lost is None
    aperiodic = GapDetector()
    for k in range(200):
        aperiodic.observe(None, (k * k) * MS)
    assert aperiodic.stamp_gaps == 0
    assert header_stamp_ns(serialize(joint_state(42))) == T0_NS + 42 * MS


def test_a_second_writer_not_yet_discovered_makes_the_drops_unknown_not_thousands():
    """Two writers of one topic (robot1's and robot2's robot_state_publisher on /tf)
    interleave their sequence numbers before discovery reports the second: the jump to
    the other writer's numbers is no drop, and from then on drops are unknown."""
    gaps = GapDetector()
    for seq in range(1, 501):                           # writer A alone
        gaps.observe(seq, None)
    assert gaps.lost == 0
    for a, b in zip(range(501, 510), range(1000, 1009)):  # B (further on) interleaves
        gaps.observe(b, None)
        gaps.observe(a, None)
    assert gaps.lost is None and gaps.several_writers
    late = GapDetector()
    for seq in (1, 2, 3, 10, 11, 5):                    # a real gap, then a second writer
        late.observe(seq, None)
    assert late.lost is None


def test_writer_throughput(tmp_path):
    writer = BagWriter(tmp_path / "fast.mcap", fsync=False)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    data = serialize(joint_state(1))
    n = 20_000
    start = time.perf_counter()
    for k in range(n):
        writer.write(js, data, T0_NS + k * MS)
        if k % 20 == 0:
            writer.tick(T0_NS + k * MS)
    writer.close()
    rate = n / (time.perf_counter() - start)
    print(f"BagWriter: {rate:.0f} msg/s")
    assert rate > MIN_WRITER_RATE


def _messages(path: Path) -> list:
    with open(path, "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        return [(c.topic, m.log_time, m.publish_time)
                for _s, c, m in reader.iter_messages(log_time_order=False)]


def test_split_repeats_latched_at_the_splits_first_log_time(tmp_path):
    """Each split starts at its own first message: the latched repeats carry that log
    time (and their original publish time), so a split's start and duration are its own."""
    writer = BagWriter(tmp_path / "run.mcap", split_duration_s=1.0)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    rd = writer.add_topic(TopicSpec("/robot_description", "std_msgs/msg/String",
                                    (TF_STATIC_QOS,)))
    writer.write(rd, serialize(String(data="urdf")), T0_NS, T0_NS - 7)
    n = 2500
    for k in range(n):
        writer.write(js, serialize(joint_state(k)), T0_NS + k * MS + 1)
    infos = writer.close()
    assert len(infos) == 3
    for index, info in enumerate(infos):
        messages = _messages(info.path)
        first_js = min(lt for t, lt, _p in messages if t == "/joint_states")
        latched = [(lt, p) for t, lt, p in messages if t == "/robot_description"]
        if index == 0:
            assert latched == [(T0_NS, T0_NS - 7)]
        else:
            assert latched == [(first_js, T0_NS - 7)]
            assert info.start_ns == first_js
            assert info.end_ns - info.start_ns < 1_000 * MS
        with open(info.path, "rb") as handle:
            stats = make_reader(handle).get_summary().statistics
        assert stats.message_start_time == info.start_ns


def test_action_feedback_and_status_types_have_definitions(tmp_path):
    """rosbag2 records ``.../_action/feedback`` and ``.../_action/status``: both get their
    full definition (the feedback type is generated from the .action file)."""
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from kr6_bringup_scripts.bag.definitions import message_class
    feedback_type = "kr6_interfaces/action/ExecuteMotion_FeedbackMessage"
    cls = message_class(feedback_type)
    msg = cls()
    msg.goal_id.uuid = list(range(16))
    msg.feedback.segment_index = 3
    msg.feedback.progress = 0.25
    msg.feedback.setpoint = joint_state(5)
    status = GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_EXECUTING)])
    writer = BagWriter(tmp_path / "act.mcap")
    fb = writer.add_topic(TopicSpec("/kr6/execute_motion/_action/feedback", feedback_type))
    st = writer.add_topic(TopicSpec("/kr6/execute_motion/_action/status",
                                    "action_msgs/msg/GoalStatusArray"))
    writer.write(fb, serialize(msg), T0_NS)
    writer.write(st, serialize(status), T0_NS + MS)
    writer.close()
    assert not writer.missing_definitions
    with open(tmp_path / "act.mcap", "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        schema = next(s for s in summary.schemas.values() if s.name == feedback_type)
        assert schema.encoding == "ros2msg"
        assert schema.data.decode().startswith(
            "unique_identifier_msgs/UUID goal_id\nkr6_interfaces/action/ExecuteMotion_Feedback feedback")
        channel = next(c for c in summary.channels.values() if c.schema_id == schema.id)
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        # mcap-ros2-support's vendored rosidl parser rejects '_' in type names (any
        # action-generated type, named as rosbag2 names it): decode the status with it,
        # the feedback with rosbags (from the schema text) and rclpy.
        (status_msg,) = [d for _s, c, _m, d in reader.iter_decoded_messages(
            topics=["/kr6/execute_motion/_action/status"])]
    assert status_msg.status_list[0].status == GoalStatus.STATUS_EXECUTING
    bag_tools.reindex(tmp_path)
    with AnyReader([tmp_path]) as reader:      # checks the RIHS01 hash of the schema text
        decoded = {c.topic: (reader.deserialize(raw, c.msgtype), bytes(raw))
                   for c, _t, raw in reader.messages()}
    got, raw = decoded["/kr6/execute_motion/_action/feedback"]
    assert got.feedback.progress == 0.25 and list(got.goal_id.uuid) == list(range(16))
    assert list(got.feedback.setpoint.position) == list(msg.feedback.setpoint.position)
    assert deserialize_message(raw, cls) == msg


def test_missing_definition_is_an_empty_schema_and_reported(tmp_path, caplog):
    writer = BagWriter(tmp_path / "x.mcap")
    topic = writer.add_topic(TopicSpec("/weird", "no_such_msgs/msg/Thing"))
    writer.write(topic, b"\x00\x01\x00\x00\x01\x02\x03\x04", T0_NS)
    writer.close()
    assert set(writer.missing_definitions) == {"no_such_msgs/msg/Thing"}
    assert any("no_such_msgs/msg/Thing" in r.getMessage() for r in caplog.records)
    with open(tmp_path / "x.mcap", "rb") as handle:
        (schema,) = make_reader(handle).get_summary().schemas.values()
    assert (schema.name, schema.encoding, schema.data) == ("no_such_msgs/msg/Thing", "", b"")


def test_rosbag2_metadata_written_when_the_file_opens(tmp_path):
    """A file that is never closed (crash) still carries the rosbag2 metadata record."""
    path = tmp_path / "open.mcap"
    writer = BagWriter(path)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    writer.write(js, serialize(joint_state(1)), T0_NS)
    crashed = path.read_bytes()
    writer.close()

    def rosbag2_records(data: bytes) -> list[dict]:
        from mcap.records import Metadata
        from mcap.stream_reader import StreamReader
        import io
        import yaml
        found = []
        try:
            for record in StreamReader(io.BytesIO(data), skip_magic=False).records:
                if isinstance(record, Metadata) and record.name == "rosbag2":
                    found.append(yaml.safe_load(record.metadata["serialized_metadata"]))
        except Exception:       # noqa: BLE001 -- the crashed copy ends mid-file
            pass
        return found

    (at_open,) = rosbag2_records(crashed)
    assert at_open["ros_distro"] == "jazzy" and at_open["storage_identifier"] == "mcap"
    complete = rosbag2_records(path.read_bytes())
    assert len(complete) == 2 and complete[-1]["message_count"] == 1


def test_serialize_raises_when_the_cdr_length_fails(monkeypatch):
    from kr6_bringup_scripts.bag import cdr

    def broken(_msg):
        raise TypeError("unsupported field type")
    monkeypatch.setattr(cdr, "cdr_length", broken)
    with pytest.raises(BagError, match="CDR length"):
        cdr.serialize(String(data="abc"))
    assert len(cdr.serialize(String(data="abc"), 12)) == 12
