"""Pure core of ``robot_state_publisher``: URDF + joint states -> ``/tf``, ``/tf_static``.

Does what ROS's robot_state_publisher does (ros/robot_state_publisher, Jazzy), on CDR
bytes so that a Python node keeps up with 250 Hz at a per-cent or two of a core (and
with the fast sim's ~8,000 messages/s):

* the URDF's joints are read once (:func:`urdf_joints`): a fixed joint is a static
  transform ``X_parent,child = X_origin``; a revolute / continuous joint moves as
  ``X_origin · Rot(axis, q)``, a prismatic one as ``X_origin · Trans(axis · q)``
  (floating and planar joints are skipped, as upstream skips floating ones);
* :meth:`RobotStateCore.tf_from_joint_state` turns one CDR ``sensor_msgs/JointState``
  into one CDR ``tf2_msgs/TFMessage``: a transform per movable joint named in the
  message, in URDF order, each stamped with the joint state's stamp, frames prefixed
  with ``frame_prefix``. As upstream, a message whose name and position counts differ is
  ignored, and a joint is published again only once its stamp is ``1/publish_frequency``
  newer than the last published one (unless ``ignore_timestamp``); a stamp older than
  the last one (a bag played again) starts over. Unlike upstream, non-finite positions
  are ignored rather than published.

The bytes are written here, without rclpy (XCDR1 little endian, alignment counted from
the body after the 4-byte encapsulation header): per name order, a template of the
whole TFMessage is built once; per message only the stamps and the 7 doubles of each
transform (translation, quaternion x, y, z, w) are packed in. Each transform is
``C0 + C1 q + C2 sin(q/2) + C3 cos(q/2)`` (:func:`motion_matrix`: the quaternion
``Q_origin ⊗ (axis sin(q/2), cos(q/2))`` is linear in sin and cos), for all joints of a
message in four numpy operations.

robot_state_publisher's thread runs the messages that need no decision of Python in C
(:mod:`kr6_description._rcl_io`: take, the same arithmetic, publish, on rcl): those of
the name order published last (:meth:`RobotStateCore.native_order`), due, finite; it
hands every other message to :meth:`RobotStateCore.tf_from_joint_state` and the core
accounts for what it published (:meth:`RobotStateCore.native_published`).
"""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from kr6_description.poses import (quaternion_from_rotation, rotation_from_quaternion,
                                   rotation_from_rpy)

#: upstream's bounds of ``publish_frequency`` (Hz)
MAX_PUBLISH_FREQUENCY = 1000.0
MOVING_TYPES = ("revolute", "continuous", "prismatic")
FIXED_TYPE = "fixed"
SKIPPED_TYPES = ("floating", "planar")
#: Distinct JointState name orders remembered (one template each).
MAX_NAME_ORDERS = 64

_CDR_LE_HEADER = b"\x00\x01\x00\x00"
_BODY = 4
_U32_LE = struct.Struct("<I")
_STAMP_LE = struct.Struct("<iI")
_TRANSFORM_LE = struct.Struct("<7d")


class RobotStateError(ValueError):
    """The robot description or a parameter cannot be used (bad URDF, bad frequency)."""


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``X_parent,child(q) = X_origin · motion(axis, q)``.

    ``p_origin`` (m) and ``quat_origin`` (xyzw) are the origin in the parent link,
    ``axis`` the unit joint axis in the child frame.
    """

    name: str
    type: str
    parent: str
    child: str
    p_origin: tuple[float, float, float]
    quat_origin: tuple[float, float, float, float]
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)

    @property
    def moving(self) -> bool:
        return self.type in MOVING_TYPES


def _floats(text: str | None, default: tuple[float, ...], what: str) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise RobotStateError(f"{what}: '{text}' is not {len(default)} numbers") from None
    if len(values) != len(default) or not all(map(math.isfinite, values)):
        raise RobotStateError(f"{what}: '{text}' is not {len(default)} finite numbers")
    return values


def urdf_joints(urdf: str) -> list[UrdfJoint]:
    """The fixed and movable joints of a URDF, in document order.

    Raises RobotStateError on text that is not a URDF robot, a joint without parent or
    child, an unknown joint type, a zero axis or malformed numbers.
    """
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise RobotStateError(f"robot_description is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise RobotStateError(f"robot_description: root element is <{root.tag}>, "
                              f"not <robot>")
    joints = []
    for element in root.findall("joint"):
        name, kind = element.get("name", ""), element.get("type", "")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise RobotStateError(f"joint '{name}': needs <parent link=..> and <child link=..>")
        if kind in SKIPPED_TYPES:
            continue
        if kind != FIXED_TYPE and kind not in MOVING_TYPES:
            raise RobotStateError(f"joint '{name}': unknown type '{kind}'")
        origin = element.find("origin")
        xyz = _floats(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0),
                      f"joint '{name}' origin xyz")
        rpy = _floats(None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0),
                      f"joint '{name}' origin rpy")
        axis_element = element.find("axis")
        axis = np.array(_floats(None if axis_element is None else axis_element.get("xyz"),
                                (1.0, 0.0, 0.0), f"joint '{name}' axis"))
        norm = float(np.linalg.norm(axis))
        if kind != FIXED_TYPE and norm == 0.0:
            raise RobotStateError(f"joint '{name}': zero axis")
        quat = quaternion_from_rotation(rotation_from_rpy(np.array(rpy)))
        joints.append(UrdfJoint(name, kind, parent.get("link"), child.get("link"),
                                xyz, tuple(quat.tolist()),
                                tuple((axis / norm).tolist()) if norm else (1.0, 0.0, 0.0)))
    return joints


def urdf_root_link(urdf: str) -> str:
    """The root link of a URDF: the one link no joint has as its child.

    Raises RobotStateError when there is not exactly one.
    """
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise RobotStateError(f"robot_description is not valid XML: {exc}") from None
    children = {child.get("link") for child in root.iter("child")}
    roots = [link.get("name") for link in root.findall("link")
             if link.get("name") not in children]
    if len(roots) != 1:
        raise RobotStateError(f"robot_description: {len(roots)} root links "
                              f"({', '.join(map(str, roots))}), not one")
    return roots[0]


def _quaternion_left_matrix(quat_xyzw: Sequence[float]) -> np.ndarray:
    """(4, 4) L with ``L @ b = quat ⊗ b`` (Hamilton product, quaternions x, y, z, w).

    Written out (not scipy ``Rotation``) because it is the *matrix* of the product: it
    makes every transform of a message one matrix product (``./kr6 bench tf``)."""
    x, y, z, w = quat_xyzw
    return np.array([[w, -z, y, x], [z, w, -x, y], [-y, x, w, z], [-x, -y, -z, w]])


def motion_matrix(joint: UrdfJoint) -> np.ndarray:
    """(7, 4) C with ``[p; quat_xyzw] = C @ [1, q, sin(q/2), cos(q/2)]`` for this joint."""
    C = np.zeros((7, 4))
    C[:3, 0] = joint.p_origin
    L = _quaternion_left_matrix(joint.quat_origin)
    if joint.type == "prismatic":
        C[:3, 1] = rotation_from_quaternion(np.array(joint.quat_origin)) @ np.array(joint.axis)
        C[3:, 0] = joint.quat_origin
    elif joint.moving:
        C[3:, 2] = L[:, :3] @ np.array(joint.axis)
        C[3:, 3] = L[:, 3]
    else:
        C[3:, 0] = joint.quat_origin
    return C


def _pad(buf: bytearray, size: int) -> None:
    buf += bytes((-(len(buf) - _BODY)) % size)


def tf_message_template(frames: Sequence[tuple[str, str]]) -> tuple[bytearray, list[int],
                                                                    list[int]]:
    """CDR of a ``tf2_msgs/TFMessage`` with one transform per (parent, child), zero stamps
    and values, and the byte offsets of each transform's stamp and of its 7 doubles."""
    buf = bytearray(_CDR_LE_HEADER)
    buf += _U32_LE.pack(len(frames))
    stamps, values = [], []
    for parent, child in frames:
        _pad(buf, 4)
        stamps.append(len(buf))
        buf += _STAMP_LE.pack(0, 0)
        for text in (parent, child):
            data = text.encode("utf-8")
            _pad(buf, 4)
            buf += _U32_LE.pack(len(data) + 1) + data + b"\x00"
        _pad(buf, 8)
        values.append(len(buf))
        buf += bytes(_TRANSFORM_LE.size)
    return buf, stamps, values


def header_stamp(data: bytes) -> tuple[int, int]:
    """(sec, nanosec) of a CDR message whose first field is a ``std_msgs/Header``."""
    return struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, _BODY)


def joint_state_names(data: bytes) -> tuple[int, int, list[str]]:
    """(start, end, names): the byte range of a CDR ``sensor_msgs/JointState``'s name
    sequence and the names (XCDR1, either endianness).

    Raises ValueError, UnicodeDecodeError or struct.error on a malformed message.
    """
    u32 = struct.Struct(("<" if data[1] & 1 else ">") + "I")
    (length,) = u32.unpack_from(data, _BODY + 8)          # after header.stamp: frame_id
    start = _BODY + (12 + length + 3) // 4 * 4
    (count,) = u32.unpack_from(data, start)
    offset = start + 4
    names = []
    for _ in range(count):
        offset = _BODY + (offset - _BODY + 3) // 4 * 4
        (length,) = u32.unpack_from(data, offset)
        if length == 0 or offset + 4 + length > len(data):
            raise ValueError("bad string in JointState.name")
        names.append(data[offset + 4: offset + 3 + length].decode("utf-8"))
        offset += 4 + length
    return start, _BODY + (offset - _BODY + 3) // 4 * 4, names


def name_block_mask(key: bytes) -> bytes:
    """0xff for every byte of a little-endian CDR name sequence (``key``, starting
    4-aligned) that carries its count, lengths or characters, 0x00 for padding: the
    serializer leaves padding bytes as they were (rclpy's writes whatever its buffer
    held), so two messages with the same names may differ there."""
    mask = bytearray(len(key))
    mask[:4] = b"\xff" * 4
    (count,) = _U32_LE.unpack_from(key, 0)
    offset = 4
    for _ in range(count):
        offset = (offset + 3) // 4 * 4
        (length,) = _U32_LE.unpack_from(key, offset)
        mask[offset:offset + 4 + length] = b"\xff" * (4 + length)
        offset += 4 + length
    return bytes(mask)


def joint_state_positions(data: bytes, names_end: int) -> tuple[float, ...]:
    """The ``position`` sequence (rad or m) of a CDR JointState whose names end at
    ``names_end`` (see :func:`joint_state_names`)."""
    order = "<" if data[1] & 1 else ">"
    (count,) = struct.unpack_from(order + "I", data, names_end)
    offset = names_end + 4
    if count:
        offset = _BODY + (offset - _BODY + 7) // 8 * 8
    return struct.unpack_from(f"{order}{count}d", data, offset)


def joint_state_batch(data: Sequence[bytes]) -> tuple[np.ndarray, list[tuple[float, ...]]]:
    """(stamps (n,) s, positions) of CDR ``sensor_msgs/JointState`` messages, in order.

    Stamps as ``time_to_seconds`` computes them (sec + nanosec * 1e-9). The messages of a
    stream (sim_robot's: one writer, the same names) share their layout: those whose
    bytes up to the positions equal the first message's (but for the stamp) and whose
    length is the same are read with numpy at once, the others one by one
    (:func:`joint_state_names`, :func:`joint_state_positions`): 1-2 us a message against
    20 (motion_server's deviation folding, ``bench/bench_motion.py``).
    """
    n = len(data)
    stamps = np.empty(n)
    positions: list[tuple[float, ...] | None] = [None] * n
    if not n:
        return stamps, []
    first = data[0]
    _start, names_end, _names = joint_state_names(first)
    order = "<" if first[1] & 1 else ">"
    (count,) = struct.unpack_from(order + "I", first, names_end)
    values = names_end + 4
    if count:
        values = _BODY + (values - _BODY + 7) // 8 * 8
    prefix = first[_BODY + 8:values]
    size = len(first)
    same = [k for k, d in enumerate(data) if len(d) == size and d[_BODY + 8:values] == prefix]
    if len(same) > 1:
        rows = np.frombuffer(b"".join(data[k] for k in same), dtype=np.uint8).reshape(-1, size)
        stamp = rows[:, _BODY:_BODY + 8].copy().view(
            np.dtype([("sec", order + "i4"), ("nanosec", order + "u4")]))[:, 0]
        stamps[same] = stamp["sec"] + stamp["nanosec"] * 1e-9
        q = rows[:, values:values + 8 * count].copy().view(order + "f8")
        for k, row in zip(same, q.tolist()):
            positions[k] = tuple(row)
    for k, d in enumerate(data):
        if positions[k] is None:
            sec, nanosec = header_stamp(d)
            stamps[k] = sec + nanosec * 1e-9
            positions[k] = joint_state_positions(d, joint_state_names(d)[1])
    return stamps, positions


@dataclass
class _NameOrder:
    """What one JointState name order maps to: the movable joints it names (URDF order),
    their index in the message (``index``), their motion matrices ``coeffs`` (n, 7, 4)
    (:func:`motion_matrix`), the CDR template of their TFMessage; ``key`` the CDR bytes of
    the name sequence it was first seen with."""

    n_names: int
    joints: list[int]
    index: list[int]
    pick: Callable[[Sequence[float]], Sequence[float]]
    coeffs: np.ndarray
    template: bytearray
    stamp_offsets: list[int]
    value_offsets: list[int]
    key: bytes = b""

    def native_args(self) -> tuple:
        """The arguments of :meth:`kr6_description._rcl_io.Relay.set_order`."""
        return (self.n_names, self.key, name_block_mask(self.key),
                np.array(self.index, dtype=np.int64), self.coeffs, bytes(self.template),
                np.array(self.stamp_offsets, dtype=np.int64),
                np.array(self.value_offsets, dtype=np.int64))


@dataclass
class RobotStateCounts:
    """What :meth:`RobotStateCore.tf_from_joint_state` did with the messages it got."""

    published: int = 0
    throttled: int = 0
    unstamped: int = 0
    invalid: int = 0
    no_known_joint: int = 0
    restarted: int = 0


@dataclass
class RobotStateCore:
    """The robot's transforms from its URDF and joint states, as CDR TFMessages.

    ``publish_frequency`` (Hz, 0 < f <= 1000): the highest rate per joint on /tf (by
    stamps); ``ignore_timestamp``: publish every joint state, whatever its stamp.
    ``world_frame`` (not prefixed; empty: none) places the URDF's root link in a frame
    shared by several robots: ``/tf_static`` then also holds ``X_world_root`` =
    ``(p_world_root, quat_world_root)`` (m, quaternion xyzw).
    """

    urdf: str
    frame_prefix: str = ""
    world_frame: str = ""
    p_world_root: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_world_root: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    publish_frequency: float = MAX_PUBLISH_FREQUENCY
    ignore_timestamp: bool = False
    counts: RobotStateCounts = field(default_factory=RobotStateCounts)

    def __post_init__(self) -> None:
        if not self.urdf.strip():
            raise RobotStateError("robot_description must not be empty")
        if not 0.0 < self.publish_frequency <= MAX_PUBLISH_FREQUENCY:
            raise RobotStateError(f"publish_frequency must be in (0, {MAX_PUBLISH_FREQUENCY:g}]"
                                  f" Hz, not {self.publish_frequency}")
        joints = urdf_joints(self.urdf)
        self.root_link = urdf_root_link(self.urdf)
        self.fixed = [j for j in joints if not j.moving]
        self.movable = [j for j in joints if j.moving]
        self._movable_index = {j.name: k for k, j in enumerate(self.movable)}
        self._C = [motion_matrix(j) for j in self.movable]
        self._interval_ns = round(1e9 / self.publish_frequency)
        self._last_ns: list[int | None] = [None] * len(self.movable)
        self._uniform: tuple[_NameOrder, int] | None = None
        self._orders: dict[bytes, _NameOrder | None] = {}
        self._by_names: dict[tuple[str, ...], _NameOrder | None] = {}

    @property
    def interval_ns(self) -> int:
        """Least stamp difference (ns) between two /tf of one joint: 1/publish_frequency."""
        return self._interval_ns

    # -- /tf_static ----------------------------------------------------------------------

    def static_message(self, stamp_ns: int) -> bytes:
        """``/tf_static``: ``X_world_root`` when there is a ``world_frame``, then every
        fixed joint ``X_origin``, stamped ``stamp_ns``."""
        p = self.frame_prefix
        frames = [(p + j.parent, p + j.child, j.p_origin, j.quat_origin) for j in self.fixed]
        if self.world_frame:
            frames.insert(0, (self.world_frame, p + self.root_link, self.p_world_root,
                              self.quat_world_root))
        buf, stamps, values = tf_message_template([f[:2] for f in frames])
        sec, nanosec = divmod(int(stamp_ns), 10**9)
        for (_parent, _child, p_origin, quat_origin), s, v in zip(frames, stamps, values):
            _STAMP_LE.pack_into(buf, s, sec, nanosec)
            _TRANSFORM_LE.pack_into(buf, v, *p_origin, *quat_origin)
        return bytes(buf)

    # -- /tf -----------------------------------------------------------------------------

    def _name_order(self, data: bytes) -> tuple[_NameOrder | None, int]:
        """The name order of this message and the offset where its names end.

        Keyed by the raw name block (no string decoding for a block seen before); a
        block that differs only in its padding bytes is parsed and finds its order by
        the names.
        """
        (frame_id_length,) = struct.unpack_from("<I" if data[1] & 1 else ">I", data,
                                                 _BODY + 8)
        start = _BODY + (12 + frame_id_length + 3) // 4 * 4
        for key, order in self._orders.items():
            if data.startswith(key, start):
                return order, start + len(key)
        start, end, names = joint_state_names(data)
        if len(self._orders) >= MAX_NAME_ORDERS:
            self._orders.clear()
        names_key = tuple(names)
        if names_key not in self._by_names:
            if len(self._by_names) >= MAX_NAME_ORDERS:
                self._by_names.clear()
            self._by_names[names_key] = self._new_order(names)
        key = bytes(data[start:end])
        order = self._orders[key] = self._by_names[names_key]
        if order is not None and not order.key and data[1] & 1:
            order.key = key             # the relay's (little endian only)
        return order, end

    def _new_order(self, names: Sequence[str]) -> _NameOrder | None:
        first: dict[str, int] = {}
        for k, name in enumerate(names):
            first.setdefault(name, k)
        picked = sorted((self._movable_index[n], k) for n, k in first.items()
                        if n in self._movable_index)
        if not picked:
            return None
        joints = [j for j, _k in picked]
        p = self.frame_prefix
        template, stamps, values = tf_message_template(
            [(p + self.movable[j].parent, p + self.movable[j].child) for j in joints])
        index = [k for _j, k in picked]
        return _NameOrder(len(names), joints, index,
                          lambda positions: [positions[k] for k in index],
                          np.array([self._C[j] for j in joints]), template, stamps, values)

    def tf_from_joint_state(self, data: bytes) -> bytes | None:
        """CDR ``/tf`` TFMessage for one CDR JointState, or None when it is not published
        (counted in :attr:`counts`). Raises ValueError/struct.error on malformed bytes."""
        counts = self.counts
        order, names_end = self._name_order(data)
        positions = joint_state_positions(data, names_end)
        if order is None:
            counts.no_known_joint += 1
            return None
        if len(positions) != order.n_names:
            counts.invalid += 1
            return None
        sec, nanosec = header_stamp(data)
        stamp = sec * 1_000_000_000 + nanosec
        if not self.ignore_timestamp and not self._due(order, stamp):
            return None
        q = order.pick(positions)
        if not all(map(math.isfinite, q)):
            counts.invalid += 1
            return None
        half = [0.5 * x for x in q]
        C = order.coeffs            # the C relay's operations, in its order (libm sin, cos)
        out = (C[:, :, 0] + C[:, :, 1] * np.array(q)[:, None]
               + C[:, :, 2] * np.array([math.sin(h) for h in half])[:, None]
               + C[:, :, 3] * np.array([math.cos(h) for h in half])[:, None]).tolist()
        buf = order.template
        for k, (s, o) in enumerate(zip(order.stamp_offsets, order.value_offsets)):
            _STAMP_LE.pack_into(buf, s, sec, nanosec)
            _TRANSFORM_LE.pack_into(buf, o, *out[k])
        for j in order.joints:
            self._last_ns[j] = stamp
        self._uniform = (order, stamp)
        counts.published += 1
        return bytes(buf)

    def native_order(self) -> tuple[_NameOrder | None, int | None]:
        """(the name order published last, its stamp in ns): what the C relay may
        publish by itself (its next message must be at least one interval newer); (None,
        None) before the first /tf, after time went backwards, or when that order has
        been seen only big endian."""
        if self._uniform is None or not self._uniform[0].key:
            return None, None
        return self._uniform

    def native_published(self, order: _NameOrder, published: int, last_ns: int) -> None:
        """Account for ``published`` messages of ``order`` that the C relay published,
        the last one stamped ``last_ns``."""
        if published:
            self.counts.published += published
            for j in order.joints:
                self._last_ns[j] = last_ns
            self._uniform = (order, last_ns)

    def _due(self, order: _NameOrder, stamp: int) -> bool:
        """Upstream's rule: publish when the stamp is at least one interval past the
        least recently published of these joints (a joint never published: past 0).

        Fast path: the joints of the order published last all carry its stamp.
        """
        if self._uniform is not None and self._uniform[0] is order:
            last = [self._uniform[1]]
        else:
            last = [self._last_ns[j] for j in order.joints]
        if any(t is not None and stamp < t for t in last):
            for j in order.joints:                # time went backwards: start over
                self._last_ns[j] = None
            self._uniform = None
            self.counts.restarted += 1
            last = [None]
        oldest = min(0 if t is None else t for t in last)
        if stamp >= oldest + self._interval_ns:
            return True
        if stamp == 0:
            self.counts.unstamped += 1
        else:
            self.counts.throttled += 1
        return False
