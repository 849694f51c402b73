"""Unit tests of robot_state_publisher's pure core (URDF joints, CDR in, CDR out) and of
the node's gate: /tf computed only while a reader matches."""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.poses import (pose_from_position_quaternion, quaternion_from_rotation,
                                   rotation_from_rpy)
from kr6_description._rcl_io import Relay
from kr6_description.robot_state import (RobotStateCore, RobotStateError, joint_state_names,
                                         joint_state_positions, name_block_mask, urdf_joints,
                                         urdf_root_link)
from kr6_description.robot_state_publisher import RobotStatePublisher
from kr6_description.urdf import generate_urdf

FRAME_TOL = 1e-12
SEED = 5
MS = 1_000_000


def joint_state(names, q, stamp_ns: int, frame_id: str = "") -> bytes:
    msg = JointState(name=list(names), position=[float(x) for x in q])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def pose(t) -> np.ndarray:
    """X_parent,child (4, 4) of a geometry_msgs/Transform."""
    r, p = t.rotation, t.translation
    return pose_from_position_quaternion(np.array([p.x, p.y, p.z]),
                                         np.array([r.x, r.y, r.z, r.w]))


def frames(msg: TFMessage) -> dict[str, tuple[str, np.ndarray]]:
    """child -> (parent, X_parent,child)."""
    return {t.child_frame_id: (t.header.frame_id, pose(t.transform)) for t in msg.transforms}


def in_base(tree: dict[str, tuple[str, np.ndarray]], frame: str, base: str) -> np.ndarray:
    X = np.eye(4)
    while frame != base:
        parent, X_pc = tree[frame]
        X, frame = X_pc @ X, parent
    return X


def test_tf_and_tf_static_compose_to_the_dh_chain_and_every_tool():
    model = default_model()
    core = RobotStateCore(generate_urdf(model, "milling_spindle"))
    static = deserialize_message(core.static_message(7 * 10**9 + 5), TFMessage)
    assert {t.child_frame_id for t in static.transforms} == \
        {model.flange_frame, model.tool_frame, *model.tools}
    assert all((t.header.stamp.sec, t.header.stamp.nanosec) == (7, 5)
               for t in static.transforms)
    rng = np.random.default_rng(SEED)
    order = list(model.joint_names)
    for k in range(200):
        q = rng.uniform(model.q_min, model.q_max)
        rng.shuffle(order)
        stamp = (100 + k) * 10**9 + k
        data = core.tf_from_joint_state(joint_state(order, [q[model.joint_names.index(n)]
                                                            for n in order], stamp, "x" * k))
        msg = deserialize_message(data, TFMessage)
        assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == \
            list(zip((model.base_frame, *model.link_names[:5]), model.link_names))
        assert all(t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == stamp
                   for t in msg.transforms)
        tree = {**frames(static), **frames(msg)}
        X_BF = dh_chain(model, q)[5]
        np.testing.assert_allclose(in_base(tree, "flange", "base_link"), X_BF, atol=FRAME_TOL)
        np.testing.assert_allclose(in_base(tree, "tool0", "base_link"),
                                   X_BF @ model.tool("milling_spindle").X_FT, atol=FRAME_TOL)
        for tool in model.tools:
            np.testing.assert_allclose(in_base(tree, tool, "base_link"),
                                       X_BF @ model.tool(tool).X_FT, atol=FRAME_TOL)
    assert core.counts.published == 200


def test_cdr_is_exact_for_a_strict_reader():
    """rosbags rejects a byte too many or too few; rclpy reads the same values."""
    model = default_model()
    core = RobotStateCore(generate_urdf(model), frame_prefix="left/")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6]
    data = core.tf_from_joint_state(joint_state(model.joint_names, q, 10**9))
    for raw in (data, core.static_message(0)):
        strict = typestore.deserialize_cdr(raw, "tf2_msgs/msg/TFMessage")
        msg = deserialize_message(raw, TFMessage)
        assert [t.child_frame_id for t in strict.transforms] == \
            [t.child_frame_id for t in msg.transforms]
        assert all(t.header.frame_id.startswith("left/") and
                   t.child_frame_id.startswith("left/") for t in msg.transforms)
        for a, b in zip(strict.transforms, msg.transforms):
            assert (a.transform.rotation.w, a.transform.translation.z) == \
                (b.transform.rotation.w, b.transform.translation.z)


def test_world_frame_places_the_prefixed_base_and_the_tool_follows():
    """world -> robot2/base_link on /tf_static at the given pose; composed with /tf and
    the fixed frames it gives X_W,tool0 = X_WB X_BF X_FT."""
    model = default_model()
    p_WB, rpy_WB = np.array([1.5, -0.25, 0.1]), np.array([0.0, 0.0, 0.7])
    core = RobotStateCore(generate_urdf(model), frame_prefix="robot2/", world_frame="world",
                          p_world_root=tuple(p_WB),
                          quat_world_root=tuple(quaternion_from_rotation(
                              rotation_from_rpy(rpy_WB))))
    static = deserialize_message(core.static_message(0), TFMessage)
    first = static.transforms[0]
    assert (first.header.frame_id, first.child_frame_id) == ("world", "robot2/base_link")
    assert len(static.transforms) == len(core.fixed) + 1
    q = np.array([0.3, -0.4, 0.5, 0.1, -0.2, 0.6])
    tf = deserialize_message(core.tf_from_joint_state(joint_state(model.joint_names, q,
                                                                  10**9)), TFMessage)
    tree = {**frames(static), **frames(tf)}
    X_WB = np.eye(4)
    X_WB[:3, :3], X_WB[:3, 3] = rotation_from_rpy(rpy_WB), p_WB
    np.testing.assert_allclose(in_base(tree, "robot2/tool0", "world"),
                               X_WB @ dh_chain(model, q)[5] @ model.tool(None).X_FT,
                               atol=FRAME_TOL)


def test_no_world_frame_by_default_and_the_root_link():
    model = default_model()
    urdf = generate_urdf(model)
    assert urdf_root_link(urdf) == model.base_frame
    static = deserialize_message(RobotStateCore(urdf).static_message(0), TFMessage)
    assert "world" not in {t.header.frame_id for t in static.transforms}
    two_roots = urdf.replace("</robot>", '<link name="loose"/></robot>')
    with pytest.raises(RobotStateError, match="2 root links"):
        urdf_root_link(two_roots)


def test_throttling_follows_upstream():
    model = default_model()
    names, q = model.joint_names, np.zeros(6)
    core = RobotStateCore(generate_urdf(model), publish_frequency=100.0)
    sent = [core.tf_from_joint_state(joint_state(names, q, 10**9 + k * MS)) for k in range(100)]
    assert sum(d is not None for d in sent) == 10                 # 1 kHz in, 100 Hz out
    assert core.counts.throttled == 90
    assert core.tf_from_joint_state(joint_state(names, q, 10**9)) is not None  # went back
    assert core.counts.restarted == 1
    assert core.tf_from_joint_state(joint_state(names, q, 0)) is None          # unstamped
    assert core.counts.unstamped == 1
    every = RobotStateCore(generate_urdf(model), publish_frequency=100.0,
                           ignore_timestamp=True)
    assert all(every.tf_from_joint_state(joint_state(names, q, 0)) is not None
               for _ in range(5))
    default = RobotStateCore(generate_urdf(model))            # every 250 Hz message
    assert all(default.tf_from_joint_state(joint_state(names, q, 10**9 + 4 * k * MS))
               is not None for k in range(50))


def test_partial_unknown_and_bad_joint_states():
    model = default_model()
    core = RobotStateCore(generate_urdf(model))
    data = core.tf_from_joint_state(joint_state(["joint_a3", "gripper", "joint_a1"],
                                                [0.3, 1.0, 0.1], 10**9))
    msg = deserialize_message(data, TFMessage)
    assert [t.child_frame_id for t in msg.transforms] == ["link_1", "link_3"]
    assert core.tf_from_joint_state(joint_state(["gripper"], [1.0], 2 * 10**9)) is None
    assert core.counts.no_known_joint == 1
    mismatch = JointState(name=list(model.joint_names), position=[0.0] * 5)
    mismatch.header.stamp.sec = 3
    assert core.tf_from_joint_state(serialize_message(mismatch)) is None
    nan = [0.0, math.nan, 0.0, 0.0, 0.0, 0.0]
    assert core.tf_from_joint_state(joint_state(model.joint_names, nan, 4 * 10**9)) is None
    assert core.counts.invalid == 2
    with pytest.raises((ValueError, UnicodeDecodeError, struct.error)):
        core.tf_from_joint_state(b"\x00\x01\x00\x00" + b"\xff" * 20)


def test_joint_state_parser_matches_rclpy():
    rng = np.random.default_rng(3)
    for k in range(50):
        n = int(rng.integers(0, 8))
        msg = JointState(name=[f"j{'x' * int(rng.integers(0, 9))}{i}" for i in range(n)],
                         position=rng.normal(size=int(rng.integers(0, 8))).tolist(),
                         velocity=rng.normal(size=2).tolist())
        msg.header.frame_id = "f" * int(rng.integers(0, 6))
        data = serialize_message(msg)
        _start, end, names = joint_state_names(data)
        assert names == list(msg.name)
        assert list(joint_state_positions(data, end)) == list(msg.position)



def test_joint_state_batch_reads_what_the_parser_reads():
    """A stream's messages of one layout (read with numpy at once) mixed with others
    (other names, frame ids, counts, padding): stamps as time_to_seconds, positions as
    joint_state_positions, in order."""
    import struct

    from kr6_description.robot_state import joint_state_batch
    from kr6_description.ros.conversions import joint_state_layout, time_to_seconds

    rng = np.random.default_rng(4)
    names = [f"joint_a{i}" for i in range(1, 7)]
    template, (stamp_at, q_at, _v_at, _e_at) = joint_state_layout(names)
    data, expected = [], []
    for k in range(60):
        if k % 7 == 3:
            msg = JointState(name=names[: int(rng.integers(0, 7))],
                             position=rng.normal(size=int(rng.integers(0, 7))).tolist())
            msg.header.frame_id = "f" * int(rng.integers(0, 4))
            msg.header.stamp.sec, msg.header.stamp.nanosec = k, int(rng.integers(0, 10**9))
            data.append(serialize_message(msg))
            expected.append((time_to_seconds(msg.header.stamp), tuple(msg.position)))
            continue
        sec, nanosec = 1_700_000_000 + k, int(rng.integers(0, 10**9))
        q = tuple(rng.normal(size=6).tolist())
        buf = bytearray(template)
        struct.pack_into("<iI", buf, stamp_at, sec, nanosec)
        struct.pack_into("<6d", buf, q_at, *q)
        data.append(bytes(buf))
        expected.append((sec + nanosec * 1e-9, q))
    for first, last in ((0, 60), (3, 60), (0, 1), (0, 0)):
        stamps, positions = joint_state_batch(data[first:last])
        want = expected[first:last]
        assert stamps.tolist() == [w[0] for w in want]
        assert positions == [w[1] for w in want]


OTHER_ROBOT = """<robot name="other">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
  <joint name="spin" type="continuous"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.4 -0.5 0.6"/><axis xyz="1 2 2"/></joint>
  <joint name="slide" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.5" rpy="0 0.3 0"/><axis xyz="0 3 4"/>
    <limit lower="0" upper="1" effort="1" velocity="1"/></joint>
  <joint name="free" type="floating"><parent link="c"/><child link="d"/></joint>
  <joint name="bolt" type="fixed"><parent link="c"/><child link="e"/></joint>
</robot>"""


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula: rotation (3, 3) by ``angle`` about the unit ``axis``."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_continuous_prismatic_fixed_and_skipped_joints():
    core = RobotStateCore(OTHER_ROBOT)
    assert [j.name for j in core.movable] == ["spin", "slide"]
    assert [j.name for j in core.fixed] == ["bolt"]
    q_spin, q_slide = 2.5, 0.7
    msg = deserialize_message(core.tf_from_joint_state(
        joint_state(["slide", "spin"], [q_slide, q_spin], 10**9)), TFMessage)
    tree = frames(msg)
    X_origin = np.eye(4)
    X_origin[:3, :3], X_origin[:3, 3] = rotation_from_rpy(np.array([0.4, -0.5, 0.6])), \
        [0.1, 0.2, 0.3]
    motion = np.eye(4)
    motion[:3, :3] = _axis_angle(np.array([1.0, 2.0, 2.0]) / 3.0, q_spin)
    np.testing.assert_allclose(tree["b"][1], X_origin @ motion, atol=FRAME_TOL)
    X_slide = np.eye(4)
    X_slide[:3, :3] = rotation_from_rpy(np.array([0.0, 0.3, 0.0]))
    X_slide[:3, 3] = [0.0, 0.0, 0.5] + X_slide[:3, :3] @ np.array([0.0, 0.6, 0.8]) * q_slide
    np.testing.assert_allclose(tree["c"][1], X_slide, atol=FRAME_TOL)


@pytest.mark.parametrize("urdf, problem", [
    ("<robot", "not valid XML"), ("<model/>", "not <robot>"),
    ('<robot><joint name="j" type="screw"><parent link="a"/><child link="b"/></joint>'
     '</robot>', "unknown type"),
    ('<robot><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<axis xyz="0 0 0"/></joint></robot>', "zero axis"),
    ('<robot><joint name="j" type="fixed"><parent link="a"/></joint></robot>', "child"),
    ('<robot><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="1 2"/></joint></robot>', "3 finite numbers"),
])
def test_bad_descriptions_are_refused(urdf, problem):
    with pytest.raises(RobotStateError, match=problem):
        urdf_joints(urdf)


def test_bad_parameters_are_refused():
    urdf = generate_urdf(default_model())
    for frequency in (0.0, -1.0, 1000.5):
        with pytest.raises(RobotStateError, match="publish_frequency"):
            RobotStateCore(urdf, publish_frequency=frequency)
    with pytest.raises(RobotStateError, match="empty"):
        RobotStateCore("  ")


class _TfPublisher:
    """The part of the node's /tf publisher the gate uses: matched readers, sent bytes."""

    def __init__(self) -> None:
        self.readers = 0
        self.sent: list[bytes] = []

    def get_subscription_count(self) -> int:
        return self.readers

    def publish(self, data: bytes) -> None:
        self.sent.append(data)


def test_no_tf_is_computed_while_no_reader_matches_then_each_is_the_cores():
    model = default_model()
    urdf = generate_urdf(model)
    tf_pub = _TfPublisher()
    node = SimpleNamespace(_tf_pub=tf_pub, core=RobotStateCore(urdf), _unheard=0,
                           _warned_unstamped=False)
    rng = np.random.default_rng(SEED)
    states = [joint_state(model.joint_names, rng.uniform(model.q_min, model.q_max),
                          10**9 + k * 4 * MS) for k in range(10)]
    for data in states[:4]:
        RobotStatePublisher._on_joint_state(node, data)
    assert tf_pub.sent == [] and node._unheard == 4 and node.core.counts.published == 0
    tf_pub.readers = 1
    for data in states[4:]:
        RobotStatePublisher._on_joint_state(node, data)
    reference = RobotStateCore(urdf)
    assert tf_pub.sent == [reference.tf_from_joint_state(d) for d in states[4:]]
    assert node._unheard == 4 and node.core.counts.published == 6


def test_the_name_block_mask_marks_counts_lengths_and_characters_not_padding():
    names = ["joint_a1", "a", "ab", "abc", "abcd"]
    data = joint_state(names, np.zeros(5), 10**9)
    start, end, parsed = joint_state_names(data)
    assert parsed == names
    mask = name_block_mask(data[start:end])
    assert len(mask) == end - start
    assert mask.count(0xFF) == 4 + sum(4 + len(n) + 1 for n in names)
    offset = 4
    for name in names:                     # each string: 4-aligned length, chars, NUL
        offset = (offset + 3) // 4 * 4
        assert mask[offset:offset + 4 + len(name) + 1] == b"\xff" * (4 + len(name) + 1)
        offset += 4 + len(name) + 1
    assert set(mask[offset:]) <= {0}


def test_the_relay_refuses_bad_arguments():
    with pytest.raises(ValueError, match="null"):
        Relay(0, 0, MS, False)
    with pytest.raises(ValueError, match="negative"):
        Relay(1, 1, -1, False)
    relay = Relay(1, 1, MS, False)         # addresses only used by drain
    order = dict(n_names=6, key=b"\x00" * 8, mask=b"\xff" * 8,
                 pick=np.arange(6, dtype=np.int64), coeffs=np.zeros((6, 7, 4)),
                 template=bytes(400), stamps=np.full(6, 8, dtype=np.int64),
                 values=np.full(6, 16, dtype=np.int64))
    relay.set_order(*order.values())
    for bad, problem in ((dict(mask=b"\xff" * 7), "mask"),
                         (dict(pick=np.arange(1, 7, dtype=np.int64)), "out of range"),
                         (dict(values=np.full(6, 399, dtype=np.int64)), "out of range"),
                         (dict(coeffs=np.zeros((5, 7, 4))), "coeffs")):
        with pytest.raises(ValueError, match=problem):
            relay.set_order(*{**order, **bad}.values())
