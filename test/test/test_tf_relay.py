"""kr6's rcl calls in C (``kr6_description._rcl_io``) on entities of the test's own node, on
its private domain: robot_state_publisher's relay against the Python core (the same /tf
bytes, in the same order, the same counts, whichever of the two publishes a message),
and ``take_all``."""

from __future__ import annotations

import struct
import time
from struct import error as struct_error

import numpy as np
import pytest
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_description import default_model
from kr6_description.robot_state import RobotStateCore, joint_state_names, name_block_mask
from kr6_description.ros import qos
from kr6_description.ros.service_thread import NotForTheExecutor, take_waiting
from kr6_description.ros.tf_relay import TfRelay
from kr6_description._rcl_io import (RUN_GUARD, RUN_NO_READER, RUN_PENDING, RUN_TIMEOUT,
                                     take_all)
from kr6_description.urdf import generate_urdf

SEED = 23
MS = 1_000_000
RECEIVE_TIMEOUT_S = 20.0
STEADY = 200                    # states of one name order that the relay publishes
TOOL = "milling_spindle"
IN, OUT = "relay_test/joint_states", "relay_test/tf"
WAIT_NS = 50_000_000            # one wait of run (ns)


def _state(names, q, stamp_ns: int, frame_id: str = "") -> bytes:
    msg = JointState(name=list(names), position=[float(x) for x in q])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def _big_endian_state(names, q, stamp_ns: int) -> bytes:
    """A JointState in big-endian CDR (no velocities, efforts), written by hand."""
    body = bytearray()

    def pad(size: int) -> None:
        body.extend(bytes(-len(body) % size))

    body += struct.pack(">iI", *divmod(stamp_ns, 10**9)) + struct.pack(">I", 1) + b"\x00"
    pad(4)
    body += struct.pack(">I", len(names))
    for name in names:
        pad(4)
        body += struct.pack(">I", len(name) + 1) + name.encode() + b"\x00"
    pad(4)
    body += struct.pack(">I", len(q))
    pad(8)
    body += struct.pack(f">{len(q)}d", *q) + struct.pack(">II", 0, 0)
    return b"\x00\x00\x00\x00" + bytes(body)


def _repadded(data: bytes) -> bytes:
    """The same joint state with other bytes in the padding of its name sequence."""
    start, end, _names = joint_state_names(data)
    mask = name_block_mask(data[start:end])
    block = bytes(b if m else 0xAB for b, m in zip(data[start:end], mask))
    assert block != data[start:end]
    return data[:start] + block + data[end:]


def _stream(rng) -> list[bytes]:
    """Joint states with every case the relay hands to Python among runs it publishes."""
    model = default_model()
    names = list(model.joint_names)
    q = lambda: rng.uniform(model.q_min, model.q_max)   # noqa: E731
    t = 10**9
    out = []

    def steady(n: int, frame_id: str = "") -> None:
        nonlocal t
        for _ in range(n):
            t += 4 * MS
            out.append(_state(names, q(), t, frame_id))

    steady(50)
    shuffled = names[::-1]
    t += 4 * MS
    out.append(_state(shuffled, q(), t))                        # another name order
    steady(20)
    out.append(_state(names, q(), t + MS // 2))                 # throttled (1 kHz)
    steady(10)
    t += 4 * MS
    out.append(_state(names, [np.nan, *q()[1:]], t))            # not finite
    out.append(_state(names, q(), 0))                           # unstamped
    steady(10, frame_id="base_link")                            # names further on
    t += 4 * MS
    out.append(_repadded(_state(names, q(), t)))                # other padding
    steady(10)
    out.append(_state(names, q(), 5 * 10**8))                   # back in time: restart
    steady(10)
    out.append(_state(names, q()[:5], t + 4 * MS))              # 6 names, 5 positions
    out.append(b"\x00\x01\x00\x00" + b"\xff" * 20)              # malformed
    out.append(_state([*names, "gripper"], [*q(), 0.01], t + 8 * MS))  # a joint more
    t += 8 * MS
    steady(10)
    t += 4 * MS
    out.append(_big_endian_state(names, q(), t))                # big endian
    steady(10)
    t += 4 * MS
    out.append(_big_endian_state(names[:2], q()[:2], t))        # an order seen only so
    steady(STEADY)
    return out


def _endpoints(ros, read_tf: bool = True):
    """(the relay's input subscription, a writer to it, its /tf publisher, what a reader
    of that /tf received), all matched."""
    node = ros.node
    inbox = node.create_subscription(JointState, IN, lambda _m: None, qos.STATE_CONSUMER,
                                     raw=True, callback_group=NotForTheExecutor())
    writer = node.create_publisher(JointState, IN, qos.STATE_CONSUMER)
    tf_pub = node.create_publisher(TFMessage, OUT, qos.TF)
    received: list[bytes] = []
    if read_tf:
        node.create_subscription(TFMessage, OUT, received.append, qos.TF, raw=True)
    assert ros.spin_until(lambda: writer.get_subscription_count() == 1 and
                          tf_pub.get_subscription_count() == int(read_tf), RECEIVE_TIMEOUT_S)
    return inbox, writer, tf_pub, received


def test_the_relay_publishes_what_the_python_core_would_bit_for_bit(ros):
    """Every case in one stream, through ``run`` as robot_state_publisher's thread."""
    urdf = generate_urdf(default_model(), TOOL)
    inbox, writer, tf_pub, received = _endpoints(ros)
    core, twin = RobotStateCore(urdf, "p/"), RobotStateCore(urdf, "p/")
    relay = TfRelay(core, inbox, tf_pub)
    wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, ros.node.context.handle)
    guard = ros.node.create_guard_condition(lambda: None, NotForTheExecutor())
    stream = _stream(np.random.default_rng(SEED))
    expected = []
    for data in stream:
        try:
            tf = twin.tf_from_joint_state(data)
        except (ValueError, struct_error):
            tf = None
        if tf is not None:
            expected.append(tf)
    for data in stream:
        writer.publish(data)
    by_python = failed = 0
    deadline = time.monotonic() + RECEIVE_TIMEOUT_S
    while relay.published + by_python + failed < len(stream):
        assert time.monotonic() < deadline, (relay.published, by_python, failed)
        with inbox.handle:
            status, pending = relay.run(wait_set, guard.handle, 0, WAIT_NS)
            assert status in (RUN_PENDING, RUN_TIMEOUT), status
        if pending is None:
            ros.spin_for(0.005)
            continue
        try:
            tf = core.tf_from_joint_state(pending)
        except (ValueError, struct_error):
            failed += 1
            continue
        by_python += 1
        if tf is not None:
            tf_pub.publish(tf)
    assert ros.spin_until(lambda: len(received) >= len(expected), RECEIVE_TIMEOUT_S), \
        (len(received), len(expected))
    assert received == expected
    assert core.counts == twin.counts
    assert relay.published >= STEADY and by_python >= 8 and failed == 1, \
        (relay.published, by_python, failed, core.counts)
    assert core.counts.throttled == core.counts.unstamped == 1
    assert core.counts.restarted == 2          # the unstamped state and the one back in time



def test_run_returns_for_the_guard_a_timeout_and_no_tf_reader(ros):
    urdf = generate_urdf(default_model(), TOOL)
    inbox, writer, tf_pub, _received = _endpoints(ros, read_tf=False)
    core = RobotStateCore(urdf)
    relay = TfRelay(core, inbox, tf_pub)
    wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, ros.node.context.handle)
    guard = ros.node.create_guard_condition(lambda: None, NotForTheExecutor())
    with inbox.handle:
        started = time.monotonic()
        assert relay.run(wait_set, guard.handle, 0, WAIT_NS) == (RUN_TIMEOUT, None)
        assert time.monotonic() - started >= 0.9 * WAIT_NS * 1e-9
        guard.trigger()
        assert relay.run(wait_set, guard.handle, 0, 10 * WAIT_NS) == (RUN_GUARD, None)
        writer.publish(_state(default_model().joint_names, np.zeros(6), 10**9))
        deadline = time.monotonic() + RECEIVE_TIMEOUT_S
        while (status := relay.run(wait_set, guard.handle, 0, WAIT_NS)[0]) == RUN_TIMEOUT:
            assert time.monotonic() < deadline
        assert status == RUN_NO_READER          # the state is left for the node to count
        with pytest.raises(ValueError, match="null"):
            relay._relay.run(0, guard.handle.pointer, None, 0, WAIT_NS)


def test_take_all_takes_every_waiting_message_as_published_oldest_first(ros):
    inbox, writer, _tf_pub, _received = _endpoints(ros, read_tf=False)
    names = default_model().joint_names
    sent = [_state(names, np.full(6, 0.1 * k), 10**9 + k * MS) for k in range(5)]
    for data in sent:
        writer.publish(data)
    taken: list[bytes] = []
    deadline = time.monotonic() + RECEIVE_TIMEOUT_S
    while len(taken) < len(sent):
        assert time.monotonic() < deadline, len(taken)
        got = take_waiting(inbox, limit=2)
        assert len(got) <= 2
        taken += got
        ros.spin_for(0.005)
    assert taken == sent and take_waiting(inbox) == []
    with pytest.raises(ValueError, match="null"):
        take_all(0, 1)
