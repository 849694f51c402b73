"""Unit tests of bag_tools: recover truncated files, info, reindex, finding split sets."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from std_msgs.msg import String
from test_bag_writer import MS, T0_NS, joint_state

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.bag.cdr import serialize
from kr6_bringup_scripts.bag.metadata import (TF_STATIC_QOS, BagError, TopicSpec,
                                              parse_qos_profiles)
from kr6_bringup_scripts.bag.writer import BagWriter

N = 2000


@pytest.fixture
def bag(tmp_path):
    """A 2 s bag, chunks closed every 0.25 s of (simulated) time."""
    writer = BagWriter(tmp_path / "run.mcap", chunk_interval_s=0.25)
    js = writer.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    rd = writer.add_topic(TopicSpec("/robot_description", "std_msgs/msg/String",
                                    (TF_STATIC_QOS,)))
    writer.write(rd, serialize(String(data="urdf")), T0_NS)
    for k in range(N):
        writer.write(js, serialize(joint_state(k)), T0_NS + k * MS + 1)
        writer.tick(T0_NS + k * MS + 1)
    writer.close()
    return tmp_path / "run.mcap"


def test_recover_truncated_file_at_any_point_keeps_whole_chunks(bag, tmp_path):
    data = bag.read_bytes()
    with open(bag, "rb") as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert len(chunks) >= 6
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    for cut in (ends[2] - 1, ends[2] + 3, ends[-1] - 100, len(data) - 40):
        truncated = tmp_path / f"cut_{cut}.mcap"
        truncated.write_bytes(data[:cut])
        result = bag_tools.recover(truncated)
        intact = sum(1 for end in ends if end <= cut)
        with open(result.output, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()],
                                 validate_crcs=True)
            summary = reader.get_summary()
            stamps = [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec
                      for _s, c, _m, d in reader.iter_decoded_messages()
                      if c.topic == "/joint_states"]
        assert summary is not None and summary.statistics.message_count == result.messages
        assert stamps == [T0_NS + k * MS for k in range(len(stamps))]
        assert result.messages == sum(1 for m in _messages(bag)
                                      if _chunk_of(m.log_time, chunks) < intact)
        assert result.source_complete is False and result.stop_reason
        channel = next(c for c in summary.channels.values() if c.topic == "/robot_description")
        assert parse_qos_profiles(channel.metadata["offered_qos_profiles"]) == [TF_STATIC_QOS]


def _messages(path):
    with open(path, "rb") as handle:
        return [m for _s, _c, m in make_reader(handle).iter_messages()]


def _chunk_of(log_time, chunks):
    return next(i for i, c in enumerate(chunks)
                if c.message_start_time <= log_time <= c.message_end_time)


def test_recover_complete_file_and_in_place(bag, tmp_path):
    result = bag_tools.recover(bag, tmp_path / "copy.mcap")
    assert result.source_complete and result.messages == N + 1
    copy = tmp_path / "second.mcap"
    copy.write_bytes(bag.read_bytes()[:-1000])
    result = bag_tools.recover(copy, in_place=True)
    assert result.output == copy and (tmp_path / "second.mcap.orig").exists()
    assert bag_tools.read_summary(copy) is not None
    with pytest.raises(BagError):
        bag_tools.recover(bag, bag)


def test_info_and_main(bag, capsys):
    info = bag_tools.bag_info(bag)
    assert info.message_count == N + 1 and not info.unfinished
    assert info.topics["/joint_states"].count == N and info.topics["/robot_description"].latched
    assert abs(info.duration_s - (N - 1) * 1e-3) < 1e-6
    assert bag_tools.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "/joint_states" in out and "Count: 2000" in out and "zstd" in out
    truncated = bag.with_name("cut.mcap")
    truncated.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    assert bag_tools.bag_info(truncated).unfinished == [truncated]
    assert bag_tools.main(["recover", str(truncated)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert bag_tools.main(["info", str(bag.with_name("missing.mcap"))]) == 1


def test_reindex_and_find_files(bag, tmp_path):
    metadata = bag_tools.reindex(tmp_path).read_text()
    assert "rosbag2_bagfile_information:" in metadata and "version: 9" in metadata
    assert bag_tools.find_bag_files(tmp_path / "run") == [bag]
    with pytest.raises(BagError):
        bag_tools.find_bag_files(tmp_path / "nothing")
