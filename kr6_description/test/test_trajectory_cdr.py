"""conversions.trajectory_cdr: the CDR bytes of the JointTrajectory trajectory_msg builds;
trajectory_fields_from_cdr: the fields of the message those (and rclpy's) bytes hold."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from kr6_description.ros.conversions import (CDR_LE_HEADER, MessageConversionError,
                                             trajectory_cdr, trajectory_fields,
                                             trajectory_fields_from_cdr, trajectory_msg)

SEED = 11
JOINTS = [f"joint_a{i}" for i in range(1, 7)]
DT = 0.004
#: What the encoding may cost per point of q, v, a (bytes): the CDR itself is 176.
BYTES_PER_POINT = 180


def _case(rng, n: int, joints: int):
    t = np.arange(n) * DT + rng.uniform(0, 2)
    return t, *rng.normal(size=(3, n, joints))


@pytest.mark.parametrize("joints", [JOINTS, ["a"], ["ab", "c"]])
@pytest.mark.parametrize("n", [0, 1, 2, 3, 17])
@pytest.mark.parametrize("frame_id", ["", "base_link", "abc"])
@pytest.mark.parametrize("with_v, with_a", [(True, True), (True, False), (False, False)])
def test_decodes_to_the_message_trajectory_msg_builds(joints, n, frame_id, with_v, with_a):
    """... and trajectory_fields_from_cdr reads the fields of that message from both
    kinds of bytes."""
    rng = np.random.default_rng(SEED + n)
    t, q, v, a = _case(rng, n, len(joints))
    args = (joints, 1234.5678901234, t, q, v if with_v else None, a if with_a else None,
            frame_id)
    data = trajectory_cdr(*args)
    msg = trajectory_msg(*args)
    assert data[:4] == CDR_LE_HEADER
    assert deserialize_message(data, JointTrajectory) == msg
    # rclpy's buffer is the same message plus slack at its end.
    rclpy_data = serialize_message(msg)
    assert len(data) <= len(rclpy_data)
    _fields_equal(trajectory_fields_from_cdr(data), trajectory_fields(msg))
    _fields_equal(trajectory_fields_from_cdr(rclpy_data), trajectory_fields(msg))


@pytest.mark.parametrize("stamp, t", [(0.0, [0.0, 0.9999999999, 1.0, 2.5]),
                                      (1.9999999999, [1e-10, 3.0000000004])])
def test_times_round_as_seconds_to_duration(stamp, t):
    q = np.zeros((len(t), 6))
    decoded = deserialize_message(trajectory_cdr(JOINTS, stamp, t, q), JointTrajectory)
    assert decoded == trajectory_msg(JOINTS, stamp, t, q)


def test_a_long_plan_is_compact_and_reads_with_an_independent_cdr_decoder():
    rng = np.random.default_rng(SEED)
    t, q, v, a = _case(rng, 20_000, 6)
    data = trajectory_cdr(JOINTS, 5.0, t, q, v, a, "base_link")
    assert len(data) <= BYTES_PER_POINT * len(t) + 200
    decoded = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(
        data, "trajectory_msgs/msg/JointTrajectory")
    assert decoded.header.frame_id == "base_link" and list(decoded.joint_names) == JOINTS
    np.testing.assert_array_equal(np.array([p.positions for p in decoded.points]), q)
    np.testing.assert_array_equal(np.array([p.velocities for p in decoded.points]), v)
    np.testing.assert_array_equal(np.array([p.accelerations for p in decoded.points]), a)
    np.testing.assert_allclose([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                                for p in decoded.points], t, rtol=0, atol=1e-9)


def _fields_equal(got, want) -> None:
    """Two TrajectoryFields are the same: names, stamp, times, every array field."""
    assert got[0] == want[0]
    assert got[1] == want[1]
    np.testing.assert_array_equal(got[2], want[2])
    for (values, counts), (values_want, counts_want) in zip(got[3:], want[3:]):
        np.testing.assert_array_equal(counts, counts_want)
        np.testing.assert_array_equal(values, values_want)


def _mixed_message(rng, n: int, joints: list[str], frame_id: str) -> JointTrajectory:
    """Points whose arrays differ in length from point to point (valid CDR, not a valid
    trajectory): every layout and alignment phase the reader must walk."""
    msg = JointTrajectory(joint_names=joints)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 17, 123_456_789
    for k in range(n):
        point = JointTrajectoryPoint()
        for name in ("positions", "velocities", "accelerations", "effort"):
            setattr(point, name, rng.normal(size=int(rng.integers(0, 8))).tolist())
        point.time_from_start.sec = k
        point.time_from_start.nanosec = int(rng.integers(0, 1_000_000_000))
        msg.points.append(point)
    return msg


@pytest.mark.parametrize("seed", range(20))
def test_cdr_fields_of_points_of_every_layout(seed):
    rng = np.random.default_rng(SEED + seed)
    msg = _mixed_message(rng, int(rng.integers(1, 40)), JOINTS[:int(rng.integers(1, 7))],
                         "f" * int(rng.integers(0, 9)))
    _fields_equal(trajectory_fields_from_cdr(serialize_message(msg)), trajectory_fields(msg))


def test_malformed_cdr_is_a_conversion_error_never_a_crash():
    rng = np.random.default_rng(SEED)
    data = serialize_message(_mixed_message(rng, 5, JOINTS, "base_link"))
    short = trajectory_cdr(JOINTS, 1.0, np.arange(3.0), np.zeros((3, 6)))
    for cut in range(len(short)):
        with pytest.raises(MessageConversionError):
            trajectory_fields_from_cdr(short[:cut])
    with pytest.raises(MessageConversionError, match="little-endian"):
        trajectory_fields_from_cdr(b"\x00\x00" + data[2:])
    # The point count is the last field of a trajectory without points.
    count_at = len(trajectory_cdr(JOINTS, 1.0, np.empty(0), np.empty((0, 6)))) - 4
    huge = bytearray(short)
    assert huge[count_at:count_at + 4] == struct.pack("<I", 3)
    huge[count_at:count_at + 4] = struct.pack("<I", 2**31)
    with pytest.raises(MessageConversionError, match="truncated at points"):
        trajectory_fields_from_cdr(bytes(huge))
    for i in range(4, len(data)):
        garbled = bytearray(data)
        garbled[i] ^= 0xFF
        try:
            trajectory_fields_from_cdr(bytes(garbled))
        except MessageConversionError:
            pass


@pytest.mark.parametrize("frame_id", ["base_link", "", "robot1/base_link", "abc"])
@pytest.mark.parametrize("n", [0, 1, 2, 57])
def test_path_cdr_is_the_path_rclpy_reads(frame_id, n):
    """nav_msgs/Path from path_cdr read back by rclpy (and by rosbags' own CDR reader):
    the frame and stamp on the path and every pose, positions exact, quaternions those
    of position_quaternion_from_pose (w >= 0), whatever padding the frame name needs."""
    from nav_msgs.msg import Path

    from kr6_description.poses import pose_from_position_quaternion
    from kr6_description.ros.conversions import path_cdr, seconds_to_time

    rng = np.random.default_rng(SEED + n)
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    X = np.array([pose_from_position_quaternion(p, q)
                  for p, q in zip(rng.normal(size=(n, 3)), quat)]).reshape(n, 4, 4)
    stamp = 1_798_000_000.123456789
    data = path_cdr(frame_id, stamp, X)
    msg = deserialize_message(data, Path)
    assert msg.header.frame_id == frame_id and msg.header.stamp == seconds_to_time(stamp)
    assert len(msg.poses) == n
    for pose, X_k, q_k in zip(msg.poses, X, quat):
        assert pose.header.frame_id == frame_id and pose.header.stamp == msg.header.stamp
        p = pose.pose.position
        assert [p.x, p.y, p.z] == X_k[:3, 3].tolist()
        o = pose.pose.orientation
        np.testing.assert_allclose([o.x, o.y, o.z, o.w], q_k if q_k[3] >= 0 else -q_k,
                                   atol=1e-15)
        assert o.w >= 0.0
    typestore = get_typestore(Stores.ROS2_JAZZY)
    other = typestore.deserialize_cdr(data, "nav_msgs/msg/Path")
    assert len(other.poses) == n and other.header.frame_id == frame_id
