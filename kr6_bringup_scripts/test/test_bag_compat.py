"""Bags written by earlier versions still read, replay and plot.

``data/recorder_0_1_computed_tf.mcap`` was written by kr6_record 0.1 (the version that
computed /tf and /tf_static from /joint_states itself) from the test publisher at 250 Hz
(/joint_states, /kr6/joint_setpoint, a latched /robot_description): 210 + 210 joint
states, 70 computed /tf, 1 /tf_static.
"""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.bag.definitions import message_class
from kr6_bringup_scripts.plots import plot_bag
from kr6_bringup_scripts.processes import node_command

OLD_BAG = Path(__file__).with_name("data") / "recorder_0_1_computed_tf.mcap"
COUNTS = {"/joint_states": 210, "/kr6/joint_setpoint": 210, "/tf": 70, "/tf_static": 1,
          "/robot_description": 1}
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 15.0


def _read(path: Path) -> dict[str, list]:
    """Topic -> [rclpy message] (CRCs checked, decoded by the real type support)."""
    out: dict[str, list] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        schemas = reader.get_summary().schemas
        for _schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append(deserialize_message(
                message.data, message_class(schemas[channel.schema_id].name)))
    return out


def test_an_old_bag_reads_in_both_readers(tmp_path):
    info = bag_tools.bag_info(OLD_BAG)
    assert not info.unfinished
    assert {n: t.count for n, t in info.topics.items() if n in COUNTS} == COUNTS
    copy = tmp_path / "bag" / OLD_BAG.name
    copy.parent.mkdir()
    shutil.copy(OLD_BAG, copy)
    bag_tools.reindex(copy.parent)
    with AnyReader([copy.parent]) as reader:
        decoded = sum(1 for c, _t, raw in reader.messages()
                      if reader.deserialize(raw, c.msgtype) is not None)
    assert decoded == info.message_count


def test_an_old_bag_plots(tmp_path):
    copy = tmp_path / OLD_BAG.name
    shutil.copy(OLD_BAG, copy)
    names = {p.name for p in plot_bag(copy)}
    assert {"recorder_0_1_computed_tf_positions.png",
            "recorder_0_1_computed_tf_tcp_path.png"} <= names
    # Its /kr6/joint_setpoint is no reference any more (the tracking error is taken
    # against /kr6/planned_trajectory at matched stamps, which this bag does not hold).


def test_an_old_bag_replays_whole(tmp_path, domain, processes):
    copy = tmp_path / "replayed.mcap"
    recorder = processes("kr6_record", node_command("kr6_record", args=[str(copy)]),
                         domain.env)
    recorder.wait_for_log("recording to", timeout_s=READY_TIMEOUT_S)
    player = processes("kr6_replay", node_command(
        "kr6_replay", args=[str(OLD_BAG), "--wait-for-subscribers", "20"]), domain.env)
    assert player.wait_exit(READY_TIMEOUT_S + 20) == 0, player.tail()
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.wait_exit(STOP_TIMEOUT_S) == 0, recorder.tail()
    before, after = _read(OLD_BAG), _read(copy)
    for topic in COUNTS:
        assert after[topic] == before[topic], f"{topic}: content or order differs"
    static = after["/tf_static"][0]
    assert [t.child_frame_id for t in static.transforms] == ["flange", "tool0"]
    assert np.isfinite([t.transform.rotation.w for m in after["/tf"]
                        for t in m.transforms]).all()
