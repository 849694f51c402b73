"""System tests: recorder, player and recovery as separate processes on private domains.

A test publisher sends /joint_states at 1 kHz, /kr6/joint_setpoint at 250 Hz and a
latched /robot_description, robot_state_publisher turns the joint states into /tf and
/tf_static (its own description remapped away); the recorder records all of it from the
wire, is stopped with SIGINT (complete file) or SIGKILL (then recovered); the bag is
replayed to a second recorder.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from _helpers import publisher_command
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.bag.definitions import message_class
from kr6_bringup_scripts.bag.metadata import summary_path
from kr6_bringup_scripts.domain import lease_domain
from kr6_bringup_scripts.processes import NodeProcess, node_command
from kr6_description import default_model
from kr6_description.dh import dh_chain

READY_TIMEOUT_S = 30.0
RECORD_S = 4.0
STOP_TIMEOUT_S = 15.0
#: The recorder's data older than this at SIGKILL must survive (chunk every 0.5 s).
CRASH_LOSS_S = 1.0
POSE_TOL_M = 1e-9
IGNORED_IN_ROUND_TRIP = {"/rosout", "/parameter_events"}
#: The recorder's own side of the match (it drops what comes before it knows a writer).
MATCHED = tuple(f"{topic}: 1 publisher(s) matched" for topic in (
    "/joint_states", "/kr6/joint_setpoint", "/robot_description", "/tf", "/tf_static"))
#: robot_state_publisher's /robot_description goes elsewhere: the test publisher's is the one.
RSP_ARGS = ["-r", "/robot_description:=/rsp/robot_description"]
#: Joint states (1 kHz) that at least must fall within the recorded /tf (1 s of them).
MIN_TF_COVERED = 1000

pytestmark = pytest.mark.timeout(180)


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _read_all(path: Path) -> dict[str, list]:
    """Topic -> [(log_time, decoded)] with mcap_ros2, CRCs checked."""
    out: dict[str, list] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def _read_rclpy(path: Path) -> dict[str, list]:
    """Topic -> [rclpy message] (decoded by the real type support)."""
    out: dict[str, list] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        for _schema, channel, message in reader.iter_messages():
            msg_type = message_class(summary.schemas[channel.schema_id].name)
            out.setdefault(channel.topic, []).append(deserialize_message(message.data,
                                                                         msg_type))
    return out


def _pose(t) -> np.ndarray:
    """4x4 of a geometry_msgs/Transform (quaternion x, y, z, w)."""
    x, y, z, w = (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return X


def _record(workdir: Path, extra_args: list[str], kill: bool = False) -> dict:
    """Publisher + recorder on a fresh domain; stop the recorder with SIGINT or SIGKILL."""
    bag = workdir / "run.mcap"
    report = workdir / "sent.json"
    started: list[NodeProcess] = []
    with lease_domain() as lease:
        try:
            recorder = NodeProcess.start("kr6_record", node_command(
                "kr6_record", args=[str(bag), *extra_args]), lease.env, workdir / "logs")
            started.append(recorder)
            recorder.wait_for_log("recording to", timeout_s=READY_TIMEOUT_S)
            started.append(NodeProcess.start("robot_state_publisher", node_command(
                "robot_state_publisher", RSP_ARGS), lease.env, workdir / "logs"))
            publisher = NodeProcess.start("publisher", publisher_command(
                report, duration_s=60.0, setpoint_hz=250.0), lease.env, workdir / "logs")
            started.append(publisher)
            recorder.wait_for_log(*MATCHED, timeout_s=READY_TIMEOUT_S)
            time.sleep(RECORD_S)
            stop_ns = time.time_ns()
            recorder.popen.send_signal(signal.SIGKILL if kill else signal.SIGINT)
            rc = recorder.wait_exit(STOP_TIMEOUT_S)
            publisher.stop()
        finally:
            for proc in reversed(started):
                proc.stop()
    return {"bag": bag, "report": json.loads(report.read_text()), "rc": rc,
            "stop_ns": stop_ns, "log": recorder.log_path.read_text(errors="replace")}


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> dict:
    """One recording stopped with SIGINT (shared by the checks and the round trip)."""
    return _record(tmp_path_factory.mktemp("record"), [])


def test_sigint_leaves_a_complete_bag_without_drops(recording):
    bag, sent = recording["bag"], recording["report"]
    assert recording["rc"] == 0, recording["log"]
    summary = json.loads(summary_path(bag).read_text())
    for topic in ("/joint_states", "/kr6/joint_setpoint"):
        assert summary["topics"][topic]["drops"] == 0
        assert summary["topics"][topic]["stamp_gaps"] == 0
    assert "/joint_states" in recording["log"] and "drops 0" in recording["log"]
    assert bag_tools.read_summary(bag) is not None
    messages = _read_all(bag)
    assert sum(len(v) for v in messages.values()) == summary["message_count"]
    for topic in ("/joint_states", "/kr6/joint_setpoint"):
        period, t0 = sent[topic]["period_ns"], sent[topic]["t0_ns"]
        index = [(_stamp_ns(m) - t0) / period for _t, m in messages[topic]]
        assert all(k == int(k) for k in index)
        assert index == list(range(int(index[0]), int(index[0]) + len(index))), \
            f"{topic}: messages missing"
        assert len(index) >= 0.8 * RECORD_S * 1e9 / period
    (description,) = messages["/robot_description"]
    assert description[1].data == "<robot name='kr6_2'/>"
    # /tf comes off the wire: robot_state_publisher's, one per joint state
    tf_stamps = {_stamp_ns(m.transforms[0]) for _t, m in messages["/tf"]}
    js_stamps = [_stamp_ns(m) for _t, m in messages["/joint_states"]]
    inside = [s for s in js_stamps if min(tf_stamps) <= s <= max(tf_stamps)]
    # (robot_state_publisher may come up seconds after the publisher on a loaded host:
    # what counts is that every joint state once it runs has its /tf.)
    assert len(inside) >= MIN_TF_COVERED and set(inside) <= tf_stamps
    assert summary["topics"]["/tf"]["drops"] == 0


def test_bag_reads_with_rosbags_and_tf_matches_the_dh_chain(recording, tmp_path):
    bag = recording["bag"]
    (tmp_path / "bag").mkdir()
    copy = tmp_path / "bag" / "run.mcap"
    copy.write_bytes(bag.read_bytes())
    bag_tools.reindex(copy.parent)
    with AnyReader([copy.parent]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        decoded = sum(1 for c, _t, raw in reader.messages()
                      if reader.deserialize(raw, c.msgtype) is not None)
    assert decoded == sum(counts.values()) == bag_tools.bag_info(bag).message_count

    messages = _read_rclpy(bag)
    model = default_model()
    (static,) = messages["/tf_static"]
    X_6F = {(t.header.frame_id, t.child_frame_id): _pose(t.transform)
            for t in static.transforms}[(model.link_names[5], model.flange_frame)]
    joint_states = {_stamp_ns(m): m for m in messages["/joint_states"]}
    # /tf of joint states the recorder got before it had matched /joint_states: skipped
    tf_recorded = [tf for tf in messages["/tf"]
                   if _stamp_ns(tf.transforms[0]) >= min(joint_states)]
    checked = 0
    for tf in tf_recorded[:: max(1, len(tf_recorded) // 20)]:
        frames = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
        assert frames == list(zip((model.base_frame, *model.link_names[:5]), model.link_names))
        X_BF = np.eye(4)
        for t in tf.transforms:
            X_BF = X_BF @ _pose(t.transform)
        X_BF = X_BF @ X_6F
        state = joint_states[_stamp_ns(tf.transforms[0])]
        q = [state.position[list(state.name).index(n)] for n in model.joint_names]
        assert np.allclose(X_BF, dh_chain(model, np.array(q))[5], atol=POSE_TOL_M)
        checked += 1
    assert checked >= 10


def test_replay_round_trip_gives_the_same_messages(recording, tmp_path, domain, processes):
    original = recording["bag"]
    copy = tmp_path / "copy.mcap"
    recorder = processes("kr6_record_2", node_command(
        "kr6_record", args=[str(copy)]), domain.env)
    recorder.wait_for_log("recording to", timeout_s=READY_TIMEOUT_S)
    info = bag_tools.bag_info(original)
    player = processes("kr6_replay", node_command(
        "kr6_replay", args=[str(original), "--wait-for-subscribers", "20"]), domain.env)
    assert player.wait_exit(READY_TIMEOUT_S + info.duration_s + 20) == 0, player.tail()
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.wait_exit(STOP_TIMEOUT_S) == 0, recorder.tail()

    before, after = _read_rclpy(original), _read_rclpy(copy)
    compared = set(before) - IGNORED_IN_ROUND_TRIP
    assert compared <= set(after), f"missing topics {compared - set(after)}"
    for topic in sorted(compared):
        assert len(after[topic]) == len(before[topic]), topic
        assert after[topic] == before[topic], f"{topic}: content or order differs"
    summary = json.loads(summary_path(copy).read_text())
    assert summary["topics"]["/joint_states"]["drops"] == 0
    span = {name: bag_tools.bag_info(path).topics for name, path in
            (("before", original), ("after", copy))}
    assert span["after"]["/joint_states"].count == span["before"]["/joint_states"].count
    with open(original, "rb") as a, open(copy, "rb") as b:
        times = [[m.log_time for _s, _c, m in make_reader(f).iter_messages(
            topics=["/joint_states"])] for f in (a, b)]
    duration = [(t[-1] - t[0]) * 1e-9 for t in times]
    assert duration[1] == pytest.approx(duration[0], abs=0.3), "original timing"


def test_sigkill_then_recover_keeps_all_but_the_last_second(tmp_path):
    run = _record(tmp_path, [], kill=True)
    bag, sent = run["bag"], run["report"]["/joint_states"]
    assert run["rc"] == -signal.SIGKILL
    assert bag_tools.read_summary(bag) is None, "a killed recorder cannot write a summary"
    result = bag_tools.recover(bag)
    assert not result.source_complete
    assert bag_tools.read_summary(result.output) is not None
    states = [m for _t, m in _read_all(result.output)["/joint_states"]]
    index = [(_stamp_ns(m) - sent["t0_ns"]) // sent["period_ns"] for m in states]
    assert index == list(range(index[0], index[0] + len(index))), "messages missing"
    deadline_k = (run["stop_ns"] - int(CRASH_LOSS_S * 1e9) - sent["t0_ns"]) // sent["period_ns"]
    assert index[-1] >= deadline_k, \
        f"lost {(deadline_k - index[-1]) * sent['period_ns'] * 1e-9:.2f} s more than allowed"
    assert result.topics["/robot_description"] == 1 and result.topics["/tf_static"] == 1
    assert os.path.exists(bag_tools.default_recovered_path(bag))


def test_best_effort_recording_counts_every_loss_and_keeps_the_latched_topic(tmp_path):
    """``--best-effort``: nothing is sent again, so a loaded host may lose samples (a
    stress run with a CPU hog: 31); every one lost is counted in the summary's drops, the
    rest is in order, and the latched topic stays reliable."""
    run = _record(tmp_path, ["--best-effort"])
    assert run["rc"] == 0, run["log"]
    summary = json.loads(summary_path(run["bag"]).read_text())
    messages = _read_all(run["bag"])
    for topic in ("/joint_states", "/kr6/joint_setpoint"):
        sent = run["report"][topic]
        index = [(_stamp_ns(m) - sent["t0_ns"]) // sent["period_ns"] for _t, m in messages[topic]]
        assert index == sorted(set(index)), f"{topic}: duplicated or out of order"
        missing = index[-1] - index[0] + 1 - len(index)
        assert summary["topics"][topic]["drops"] == missing, f"{topic}: {missing} missing"
        assert len(index) >= 0.8 * RECORD_S * 1e9 / sent["period_ns"]
    (description,) = messages["/robot_description"]      # latched: still reliable
    assert description[1].data == "<robot name='kr6_2'/>"
