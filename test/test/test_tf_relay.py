"""kr6's rcl calls in C (``kr6_description._rcl_io``) on entities of the test's own node, on
its private domain: robot_state_publisher's relay against the Python core (the same /tf
bytes, in the same order, the same counts, whichever of the two publishes a message),
``take_all``, and ``paced_run`` (sim_robot's loop while the robot holds)."""

from __future__ import annotations

import struct
import time
from struct import error as struct_error

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_description import default_model
from kr6_description.robot_state import RobotStateCore, joint_state_names, name_block_mask
from kr6_description.ros import qos
from kr6_description.ros.service_thread import NotForTheExecutor, take_waiting
from kr6_description.ros.tf_relay import TfRelay
from kr6_description._rcl_io import (RUN_DATA, RUN_GUARD, RUN_NO_READER, RUN_PENDING,
                                     RUN_TICK, RUN_TIMEOUT, paced_run, take_all)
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


PACED_TICKS = 25
PACED_STEP_S = 0.001            # one step of the paced loop (s)
PACED_PER_WAKE = 4              # steps per wake-up: 4 ms between wake-ups


def _paced_endpoints(ros):
    """(two command subscriptions of the paced loop, a writer to the first, the loop's
    publisher, what a reader of it received, a wait set for the two), all matched."""
    node = ros.node
    group = NotForTheExecutor()
    commands = [node.create_subscription(JointState, f"paced_test/command_{i}",
                                         lambda _m: None, qos.COMMAND, raw=True,
                                         callback_group=group) for i in range(2)]
    writer = node.create_publisher(JointState, "paced_test/command_0", qos.COMMAND)
    out = node.create_publisher(JointState, "paced_test/out", qos.STATE_CONSUMER)
    received: list[bytes] = []
    node.create_subscription(JointState, "paced_test/out", received.append,
                             qos.STATE_CONSUMER, raw=True)
    assert ros.spin_until(lambda: writer.get_subscription_count() == 1 and
                          out.get_subscription_count() == 1, RECEIVE_TIMEOUT_S)
    wait_set = _rclpy.WaitSet(2, 0, 0, 0, 0, 0, ros.context.handle)
    return commands, writer, out, received, wait_set


def _paced_run(commands, out, wait_set, buffer, tick, wall0, k=0):
    with commands[0].handle, commands[1].handle, out.handle, wait_set:
        return paced_run(wait_set.pointer, [c.handle.pointer for c in commands],
                         out.handle.pointer, buffer, tick, wall0, 0, PACED_STEP_S, k,
                         PACED_PER_WAKE)


def test_paced_run_ticks_when_due_publishes_each_buffer_and_stops_for_data(ros):
    """Each tick at its due time (never before), each buffer it wrote published in
    order, k advanced per wake-up; the tick's False ends the loop before its wake-up; a
    command waiting ends it too, and stays for Python to take."""
    commands, writer, out, received, wait_set = _paced_endpoints(ros)
    names = default_model().joint_names
    buffer = bytearray(_state(names, np.zeros(6), 10**9))
    wall0 = time.monotonic()
    ticks: list[tuple[float, float]] = []
    sent: list[bytes] = []

    def tick(lag: float) -> bool:
        if len(ticks) == PACED_TICKS:
            return False
        ticks.append((time.monotonic(), lag))
        buffer[:] = _state(names, np.full(6, 0.01 * len(ticks)), 10**9 + len(ticks) * MS)
        sent.append(bytes(buffer))
        return True

    status, k = _paced_run(commands, out, wait_set, buffer, tick, wall0, k=8)
    assert status == RUN_TICK and k == 8 + PACED_TICKS * PACED_PER_WAKE
    for n, (called, lag) in enumerate(ticks, start=1):
        due = wall0 + (8 + n * PACED_PER_WAKE) * PACED_STEP_S
        assert lag >= 0.0 and called >= due, (n, called - due)
    assert ros.spin_until(lambda: len(received) == len(sent), RECEIVE_TIMEOUT_S)
    assert received == sent

    writer.publish(_state(names, np.zeros(6), 10**9))
    assert ros.spin_until(lambda: writer.wait_for_all_acked(Duration(seconds=0.01)),
                          RECEIVE_TIMEOUT_S)
    late: list[float] = []
    # The first wake-up is due in RECEIVE_TIMEOUT_S (the bound if the data went unseen:
    # the tick then ends the loop).
    status, k = _paced_run(commands, out, wait_set, buffer,
                           lambda lag: late.append(lag) or False,
                           time.monotonic() + RECEIVE_TIMEOUT_S)
    assert (status, k, late) == (RUN_DATA, 0, [])
    assert len(take_waiting(commands[0])) == 1 and take_waiting(commands[1]) == []


def test_paced_run_raises_the_ticks_error_and_refuses_bad_arguments(ros):
    commands, _writer, out, _received, wait_set = _paced_endpoints(ros)

    def tick(_lag: float) -> bool:
        raise ZeroDivisionError("on purpose")

    with pytest.raises(ZeroDivisionError, match="on purpose"):
        _paced_run(commands, out, wait_set, bytearray(8), tick, time.monotonic())
    with pytest.raises(ValueError, match="bytearray"):
        _paced_run(commands, out, wait_set, b"bytes", tick, time.monotonic())
    with pytest.raises(ValueError, match="null"):
        paced_run(0, [1], 1, bytearray(8), tick, 0.0, 0, PACED_STEP_S, 0, 1)
    with pytest.raises(ValueError, match="subscriptions"):
        paced_run(1, [], 1, bytearray(8), tick, 0.0, 0, PACED_STEP_S, 0, 1)
