"""Every message <-> numpy conversion of the project, in one place.

Joint vectors are (6,) float arrays in joint_a1..joint_a6 order (rad, rad/s, N*m);
wrenches are [f; n] (6,) in the message's frame. Malformed input raises
:class:`MessageConversionError` whose ``field`` names the offending message field, so a
node can answer with an error code and a message instead of dying.
"""

from __future__ import annotations

import array
import math
import struct
import sys
from typing import TYPE_CHECKING, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, Wrench
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from kr6_description.poses import (UNIT_QUATERNION_TOLERANCE, InvalidPoseError,
                                   InvalidQuaternionError, pose_from_floats,
                                   position_quaternion_floats, position_quaternion_from_pose)

if TYPE_CHECKING:
    from diagnostic_msgs.msg import DiagnosticArray

N_JOINTS = 6
#: Joint positions more than this (rad: one turn) outside the joint limits are
#: physically absurd: the services refuse them (:func:`absurd_positions`).
ABSURD_POSITION_MARGIN = 2.0 * math.pi
#: Longest vector :func:`outside_bounds` checks on Python floats.
_FLOAT_PATH_MAX = 16


class MessageConversionError(ValueError):
    """A message field cannot be converted; ``field`` names it."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field


def vector_from_field(values: Sequence[float], field: str, length: int = N_JOINTS,
                      empty: np.ndarray | None = None) -> np.ndarray:
    """A float64[] field as an array of ``length`` finite values.

    An empty field gives ``empty`` (zeros if None); any other length is an error.
    """
    if len(values) == 0:
        return np.zeros(length) if empty is None else np.array(empty, dtype=float)
    if len(values) != length:
        raise MessageConversionError(field, f"expected {length} values, got {len(values)}")
    floats = [float(v) for v in values]
    if not all(map(math.isfinite, floats)):
        bad = next(i for i, v in enumerate(floats) if not math.isfinite(v))
        raise MessageConversionError(field, f"value {bad} is {floats[bad]} (NaN or infinity)")
    return np.array(floats)


def outside_bounds(values: np.ndarray, lower: np.ndarray | float, upper: np.ndarray | float,
                   field: str, names: Sequence[str], unit: str) -> str:
    """'' when ``lower <= values <= upper`` everywhere, else which element is outside.

    The servers' range checks of (finite) request fields and results: the text names
    the field, the element and the bounds, e.g. ``velocity: joint_a1 = 30 rad/s outside
    [-27.2, 27.2] rad/s``.
    """
    values = np.asarray(values, dtype=float)
    if _within(values, lower, upper):
        return ""
    outside = (values < lower) | (values > upper)
    if not outside.any():               # NaN: not this check's to report
        return ""
    lower = np.broadcast_to(np.asarray(lower, dtype=float), values.shape)
    upper = np.broadcast_to(np.asarray(upper, dtype=float), values.shape)
    i = int(np.argmax(outside))
    return (f"{field}: {names[i]} = {values[i]:.6g} {unit} outside "
            f"[{lower[i]:.6g}, {upper[i]:.6g}] {unit}")


def _within(values: np.ndarray, lower: np.ndarray | float, upper: np.ndarray | float,
            margin: float = 0.0) -> bool:
    """True if ``lower - margin <= values <= upper + margin`` everywhere (False for NaN).

    For a short vector (a request's field) on Python floats: a fraction of the numpy
    comparisons' cost there (``bench/bench_moveit.py``, the handlers in-process).
    """
    n = values.size
    if n <= _FLOAT_PATH_MAX:
        lo = lower.ravel().tolist() if isinstance(lower, np.ndarray) else [lower] * n
        hi = upper.ravel().tolist() if isinstance(upper, np.ndarray) else [upper] * n
    if n > _FLOAT_PATH_MAX or len(lo) != n or len(hi) != n:
        return bool(np.all((values >= np.asarray(lower) - margin)
                           & (values <= np.asarray(upper) + margin)))
    for x, a, b in zip(values.ravel().tolist(), lo, hi):
        if not a - margin <= x <= b + margin:
            return False
    return True


def absurd_positions(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, field: str,
                     names: Sequence[str]) -> str:
    """'' unless a joint of q (rad) lies more than :data:`ABSURD_POSITION_MARGIN` outside
    ``[q_min, q_max]``; then which (for a service's refusal)."""
    if _within(q, q_min, q_max, ABSURD_POSITION_MARGIN):
        return ""
    return outside_bounds(q, q_min - ABSURD_POSITION_MARGIN, q_max + ABSURD_POSITION_MARGIN,
                          field, names, "rad")


def q_from_joint_state(msg: JointState, joint_names: Sequence[str],
                       field: str = "robot_state", allow_empty: bool = False) -> np.ndarray:
    """Joint positions of ``msg`` in ``joint_names`` order.

    Names may come in any order (mapped by name) or be empty (positions then in
    ``joint_names`` order). Unknown, missing or repeated names, a wrong number of
    positions and NaN/inf are errors. ``allow_empty``: no positions at all gives zeros.
    """
    return q_from_names_positions(list(msg.name), list(msg.position), joint_names, field,
                                  allow_empty)


def q_from_names_positions(names: list[str], positions: list[float],
                           joint_names: Sequence[str], field: str = "robot_state",
                           allow_empty: bool = False) -> np.ndarray:
    """:func:`q_from_joint_state` of a joint state's ``name`` and ``position`` lists."""
    if len(positions) == len(joint_names) and names == list(joint_names):
        total = sum(positions)
        if total - total == 0.0:        # all finite (else the checks below say which)
            return np.array(positions, dtype=float)
    if not names:
        if positions:
            return vector_from_field(positions, f"{field}.position", len(joint_names))
        if allow_empty:
            return np.zeros(len(joint_names))
        raise MessageConversionError(f"{field}.position",
                                     f"expected {len(joint_names)} values, got 0")
    if len(names) != len(positions):
        raise MessageConversionError(
            f"{field}.position", f"{len(positions)} positions for {len(names)} names")
    index = {name: i for i, name in enumerate(names)}
    if len(index) != len(names):
        raise MessageConversionError(f"{field}.name", "a joint name is repeated")
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise MessageConversionError(
            f"{field}.name", f"unknown joint '{unknown[0]}' (joints: {', '.join(joint_names)})")
    missing = [n for n in joint_names if n not in index]
    if missing:
        raise MessageConversionError(f"{field}.name", f"joint '{missing[0]}' is missing")
    q = [float(positions[index[n]]) for n in joint_names]
    if not all(map(math.isfinite, q)):
        bad = next(n for n, v in zip(joint_names, q) if not math.isfinite(v))
        raise MessageConversionError(f"{field}.position", f"{bad} is NaN or infinity")
    return np.array(q)


def joint_state_from_arrays(joint_names: Sequence[str], q: np.ndarray,
                            v: np.ndarray | None = None, tau: np.ndarray | None = None,
                            stamp: Time | None = None) -> JointState:
    """A JointState named ``joint_names`` (joint order) with positions, velocities, efforts."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(joint_names)
    msg.position = np.asarray(q, dtype=float).tolist()
    if v is not None:
        msg.velocity = np.asarray(v, dtype=float).tolist()
    if tau is not None:
        msg.effort = np.asarray(tau, dtype=float).tolist()
    return msg


def fill_joint_state(msg: JointState, joint_names: Sequence[str], q: np.ndarray) -> JointState:
    """Write names and positions q (6,) into an existing JointState (no new message)."""
    msg.name = list(joint_names)
    positions = array.array("d")
    positions.frombytes(np.ascontiguousarray(q, dtype=float).tobytes())
    msg.position = positions
    return msg


def wrench_to_array(msg: Wrench, field: str = "tool_wrench") -> np.ndarray:
    """[fx, fy, fz, nx, ny, nz] (N, N*m) of a Wrench; NaN/inf is an error."""
    w = np.array([msg.force.x, msg.force.y, msg.force.z,
                  msg.torque.x, msg.torque.y, msg.torque.z], dtype=float)
    if not np.isfinite(w).all():
        raise MessageConversionError(field, "contains NaN or infinity")
    return w


def time_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time as float seconds."""
    return sec_nanosec_to_seconds(stamp.sec, stamp.nanosec)


def _sec_nanosec(seconds: float) -> tuple[int, int]:
    """Whole seconds (floor) and nanoseconds in [0, 1e9) of float seconds."""
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def seconds_to_time(seconds: float) -> Time:
    """Float seconds (>= 0) as builtin_interfaces/Time."""
    sec, nanosec = _sec_nanosec(seconds)
    return Time(sec=sec, nanosec=nanosec)


def duration_to_seconds(duration: Duration) -> float:
    """builtin_interfaces/Duration as float seconds (may be negative)."""
    return sec_nanosec_to_seconds(duration.sec, duration.nanosec)


def sec_nanosec_to_seconds(sec: int, nanosec: int) -> float:
    """Float seconds of a Time's or Duration's ``sec`` and ``nanosec``."""
    return sec + nanosec * 1e-9


def seconds_to_duration(seconds: float) -> Duration:
    """Float seconds as builtin_interfaces/Duration (nanosec in [0, 1e9))."""
    sec, nanosec = _sec_nanosec(seconds)
    return Duration(sec=sec, nanosec=nanosec)


#: CDR little-endian encapsulation header of a serialized message (rmw_fastrtps).
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_POINT_ARRAYS = ("positions", "velocities", "accelerations", "effort")
#: The values and counts of one array field of every point of a trajectory:
#: ``values`` (N, width) float, row k zero beyond its ``counts[k]`` (N,) values.
PointArrays = tuple[np.ndarray, np.ndarray]
#: (joint names, header stamp (s; 0 = start now), time_from_start (N,) s, and the
#: points' positions, velocities, accelerations, effort as :data:`PointArrays`).
TrajectoryFields = tuple[list[str], float, np.ndarray, PointArrays, PointArrays,
                         PointArrays, PointArrays]


def point_arrays(rows: Sequence[Sequence[float]]) -> PointArrays:
    """One array field of every point (a sequence per point) as :data:`PointArrays`."""
    counts = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    width = int(counts.max(initial=0))
    if (counts == width).all():
        return np.array(rows, dtype=float).reshape(len(rows), width), counts
    values = np.zeros((len(rows), width))
    for k, row in enumerate(rows):
        values[k, :len(row)] = row
    return values, counts


def trajectory_fields(msg: JointTrajectory) -> TrajectoryFields:
    """A JointTrajectory's content as arrays, for the controller's validation."""
    points = msg.points
    t = np.fromiter((duration_to_seconds(p.time_from_start) for p in points), dtype=float,
                    count=len(points))
    return (list(msg.joint_names), time_to_seconds(msg.header.stamp), t,
            *(point_arrays([getattr(p, name) for p in points]) for name in _POINT_ARRAYS))


def _trajectory_arrays(t: np.ndarray, q: np.ndarray, v: np.ndarray | None,
                       a: np.ndarray | None) -> tuple[np.ndarray, list[np.ndarray]]:
    """(N,) times (s) and the (N, n) q, v, a of a trajectory's points ((N, 0) if not given)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    return t, [np.asarray(x, dtype=float).reshape(len(t), -1) if x is not None and len(t)
               else np.empty((len(t), 0)) for x in (q, v, a)]


def _header_stamp(stamp: float) -> Time:
    """A trajectory's header stamp: ``stamp`` (s), or zero ("start now") if not > 0."""
    return seconds_to_time(stamp) if stamp > 0.0 else Time()


def trajectory_msg(joint_names: Sequence[str], stamp: float, t: np.ndarray,
                   q: np.ndarray, v: np.ndarray | None = None,
                   a: np.ndarray | None = None, frame_id: str = "") -> JointTrajectory:
    """A JointTrajectory from (N,) times from ``stamp`` (s) and (N, 6) q, v, a."""
    msg = JointTrajectory(joint_names=list(joint_names))
    msg.header.stamp = _header_stamp(stamp)
    msg.header.frame_id = frame_id
    t, arrays = _trajectory_arrays(t, q, v, a)
    q_rows, v_rows, a_rows = (x.tolist() for x in arrays)
    msg.points = [JointTrajectoryPoint(positions=q_rows[k], velocities=v_rows[k],
                                       accelerations=a_rows[k],
                                       time_from_start=seconds_to_duration(tk))
                  for k, tk in enumerate(t.tolist())]
    return msg


class _CdrWriter:
    """XCDR1 bytes of a message, field by field, in ``order`` ('<' little-endian with
    :data:`CDR_LE_HEADER`, '>' big-endian); alignment counts from the body's start."""

    def __init__(self, order: str = "<") -> None:
        self.order = order
        self.buf = bytearray(CDR_LE_HEADER if order == "<" else b"\x00\x00\x00\x00")

    @property
    def offset(self) -> int:
        """Bytes written so far, the encapsulation header included."""
        return len(self.buf)

    def pad(self, n: int) -> None:
        self.buf.extend(bytes(-(len(self.buf) - len(CDR_LE_HEADER)) % n))

    def u32(self, value: int) -> None:
        self.pad(4)
        self.buf.extend(struct.pack(self.order + "I", value))

    def stamp(self, sec: int, nanosec: int) -> None:
        self.pad(4)
        self.buf.extend(struct.pack(self.order + "iI", sec, nanosec))

    def string(self, text: str) -> None:
        raw = text.encode("utf-8") + b"\0"
        self.u32(len(raw))
        self.buf.extend(raw)


def joint_state_layout(joint_names: Sequence[str], frame_id: str = ""
                       ) -> tuple[bytearray, tuple[int, int, int, int]]:
    """A CDR ``sensor_msgs/JointState`` of these names, zero stamp and six zeros in each
    of position, velocity and effort, in this host's byte order (XCDR1), and the byte
    offsets of its stamp (sec, nanosec) and of the three value sequences' doubles: a
    template that a writer fills in place (sim_robot: ``_physics_kernel.pack_state``)
    and publishes as it is. Equal to ``serialize_message`` of that message (tested).
    """
    cdr = _CdrWriter("<" if sys.byteorder == "little" else ">")
    stamp = cdr.offset
    cdr.stamp(0, 0)
    cdr.string(frame_id)
    cdr.u32(len(joint_names))
    for name in joint_names:
        cdr.string(name)
    values = []
    for _ in range(3):
        cdr.u32(len(joint_names))
        cdr.pad(8)
        values.append(cdr.offset)
        cdr.buf.extend(bytes(8 * len(joint_names)))
    return cdr.buf, (stamp, *values)


def trajectory_cdr(joint_names: Sequence[str], stamp: float, t: np.ndarray,
                   q: np.ndarray, v: np.ndarray | None = None,
                   a: np.ndarray | None = None, frame_id: str = "") -> bytes:
    """The serialized (CDR) bytes of :func:`trajectory_msg` of the same arguments.

    The message ``rclpy.serialization.serialize_message(trajectory_msg(...))`` holds
    (that one leaves its padding bytes uninitialised and slack at its end), publishable
    as it is (``publisher.publish(data)``), but built with numpy: 176 bytes and under
    2 us per point of q, v, a, where the message costs 0.7-1.5 kB of Python objects
    and about 18 us per point (a 5,000-segment program can have 200,000 points or more;
    ``bench/bench_memory.py``).
    """
    t, arrays = _trajectory_arrays(t, q, v, a)
    arrays.append(np.empty((len(t), 0)))        # no efforts
    cdr = _CdrWriter()
    header = _header_stamp(stamp)
    cdr.stamp(header.sec, header.nanosec)
    cdr.string(frame_id)
    cdr.u32(len(joint_names))
    for name in joint_names:
        cdr.string(name)
    cdr.u32(len(t))
    buf = cdr.buf
    sec = np.floor(t)
    nanosec = np.rint((t - sec) * 1e9).astype(np.int64)
    sec = sec.astype(np.int64) + (nanosec >= 1_000_000_000)
    nanosec = np.where(nanosec >= 1_000_000_000, nanosec - 1_000_000_000, nanosec)
    counts = [x.shape[1] for x in arrays]
    k, phase = 0, (len(buf) - len(CDR_LE_HEADER)) % 8
    parts: list = [buf]
    while k < len(t):
        dtype, size = _point_dtype(phase, counts)
        # Points of one phase up to where the phase changes (at most 2 kinds of point).
        run = len(t) - k if size % 8 == 0 else 1
        block = np.zeros(run, dtype=dtype)
        for name, x, n in zip(_POINT_ARRAYS, arrays, counts):
            block[f"{name}_n"] = n
            if n:
                block[name] = x[k:k + run]
        block["sec"], block["nanosec"] = sec[k:k + run], nanosec[k:k + run]
        parts.append(block.data)
        k, phase = k + run, (phase + size * run) % 8
    return b"".join(parts)


def _point_dtype(phase: int, counts: Sequence[int]) -> tuple[np.dtype, int]:
    """The numpy record of one JointTrajectoryPoint starting at ``phase`` (its CDR offset
    mod 8: float64 arrays are 8-aligned) with ``counts`` values per array; its size."""
    names, formats, offsets, offset = [], [], [], 0
    for name, n in zip(_POINT_ARRAYS, counts):
        names.append(f"{name}_n"), formats.append("<u4"), offsets.append(offset)
        offset += 4
        if n:
            offset += -(phase + offset) % 8
            names.append(name), formats.append(("<f8", (n,))), offsets.append(offset)
            offset += 8 * n
    names += ["sec", "nanosec"]
    formats += ["<i4", "<u4"]
    offsets += [offset, offset + 4]
    offset += 8
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": offset}), offset


class _CdrReader:
    """Reads a little-endian CDR buffer (offsets from after its encapsulation header);
    every read is bounds-checked: a short or malformed buffer raises
    :class:`MessageConversionError`."""

    def __init__(self, data: bytes, field: str) -> None:
        if bytes(data[:2]) != CDR_LE_HEADER[:2]:
            raise MessageConversionError(field, f"not little-endian CDR (header "
                                         f"{bytes(data[:4]).hex()})")
        self.buf = memoryview(data)[len(CDR_LE_HEADER):]
        self.pos = 0
        self.field = field

    def need(self, n: int, what: str) -> None:
        if n < 0 or self.pos + n > len(self.buf):
            raise MessageConversionError(self.field, f"truncated at {what} (byte {self.pos}"
                                         f" of {len(self.buf)})")

    def align(self, n: int) -> None:
        self.pos += -self.pos % n

    def u32(self, what: str) -> int:
        self.align(4)
        self.need(4, what)
        value = struct.unpack_from("<I", self.buf, self.pos)[0]
        self.pos += 4
        return value

    def string(self, what: str) -> str:
        n = self.u32(what)
        self.need(n, what)
        raw = bytes(self.buf[self.pos:self.pos + n])
        if n == 0 or raw[-1] != 0:
            raise MessageConversionError(self.field, f"{what} is not a terminated string")
        self.pos += n
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError as exc:
            raise MessageConversionError(self.field, f"{what}: {exc}") from None

    def point_counts(self, k: int) -> list[int]:
        """The array lengths of the JointTrajectoryPoint at the current offset (not
        consumed)."""
        start, counts = self.pos, []
        for name in _POINT_ARRAYS:
            n = self.u32(f"points[{k}].{name}")
            if n:
                self.align(8)
                self.need(8 * n, f"points[{k}].{name}")
                self.pos += 8 * n
            counts.append(n)
        self.pos = start
        return counts


def trajectory_fields_from_cdr(data: bytes) -> TrajectoryFields:
    """:func:`trajectory_fields` of a serialized JointTrajectory (a raw subscription's
    CDR bytes), read with numpy: points of one layout are one structured view of the
    buffer (:func:`_point_dtype`, as :func:`trajectory_cdr` writes them).

    A 1,550-point window of motion_server on simulated time is read and validated in
    about 0.4 ms where the message path takes 16 ms (``bench/bench_trajectory_intake.py``):
    at the fast sim's ~50x real time that was seconds of simulated time per window.
    """
    cdr = _CdrReader(data, "joint_trajectory")
    cdr.need(8, "header.stamp")
    sec, nanosec = struct.unpack_from("<iI", cdr.buf, 0)
    cdr.pos = 8
    cdr.string("header.frame_id")
    joint_names = [cdr.string(f"joint_names[{i}]")
                   for i in range(cdr.u32("joint_names"))]
    n = cdr.u32("points")
    # The smallest point is 24 bytes: a count that cannot fit is malformed.
    cdr.need(24 * n, "points")
    runs: list[tuple[int, np.ndarray, list[int]]] = []
    k = 0
    while k < n:
        cdr.align(4)
        counts = cdr.point_counts(k)
        dtype, size = _point_dtype(cdr.pos % 8, counts)
        cdr.need(size, f"points[{k}]")
        fits = (len(cdr.buf) - cdr.pos) // size
        count = min(n - k, fits) if size % 8 == 0 else 1
        block = np.frombuffer(cdr.buf, dtype=dtype, count=count, offset=cdr.pos)
        same = np.ones(count, dtype=bool)
        for name, c in zip(_POINT_ARRAYS, counts):
            same &= block[f"{name}_n"] == c
        run = count if same.all() else int(np.argmin(same))
        runs.append((k, block[:run], counts))
        cdr.pos += run * size
        k += run
    t = np.empty(n)
    widths = [max((r[2][i] for r in runs), default=0) for i in range(len(_POINT_ARRAYS))]
    arrays = [(np.zeros((n, w)), np.zeros(n, dtype=np.int64)) for w in widths]
    for k, block, counts in runs:
        end = k + len(block)
        t[k:end] = block["sec"] + block["nanosec"] * 1e-9
        for (values, lengths), name, c in zip(arrays, _POINT_ARRAYS, counts):
            lengths[k:end] = c
            if c:
                values[k:end, :c] = block[name]
    return (joint_names, sec + nanosec * 1e-9, t, *arrays)


def path_cdr(frame_id: str, stamp: float, X: np.ndarray) -> bytes:
    """The serialized (CDR) nav_msgs/Path of the poses X (N, 4, 4) in ``frame_id``, the
    path and every pose stamped ``stamp`` (s), publishable as it is.

    What ``serialize_message`` of that Path holds (positions in m, xyzw quaternions with
    w >= 0, from :func:`~kr6_description.poses.position_quaternion_from_pose`), built
    with numpy: as a Path of PoseStamped messages, 2,000 poses cost motion_server 0.1 s
    of Python per plan, a third of its work while a 6 s PTP ran (py-spy,
    ``bench/bench_motion.py``); this is a few ms.
    """
    X = np.asarray(X, dtype=float).reshape(-1, 4, 4)
    values = np.zeros((len(X), 7), dtype="<f8")
    if len(X):
        p, quat = position_quaternion_from_pose(X)
        values[:, :3], values[:, 3:] = p, quat
    time_ = seconds_to_time(stamp)
    cdr = _CdrWriter()
    cdr.stamp(time_.sec, time_.nanosec)
    cdr.string(frame_id)
    cdr.u32(len(X))
    if not len(X):
        return bytes(cdr.buf)
    # Every PoseStamped: its header from a 4-aligned offset, padding, the pose's seven
    # doubles; from the second on they all start 8-aligned, so their bytes are one row.
    cdr.stamp(time_.sec, time_.nanosec)
    cdr.string(frame_id)
    cdr.pad(8)
    cdr.buf.extend(values[0].tobytes())
    row = _CdrWriter()          # from body offset 0: 8-aligned, as every later element
    row.stamp(time_.sec, time_.nanosec)
    row.string(frame_id)
    row.pad(8)
    prefix = np.frombuffer(bytes(row.buf[len(CDR_LE_HEADER):]), dtype=np.uint8)
    rows = np.empty((len(X) - 1, len(prefix) + 56), dtype=np.uint8)
    rows[:, :len(prefix)] = prefix
    rows[:, len(prefix):] = values[1:].view(np.uint8).reshape(-1, 56)
    return bytes(cdr.buf) + rows.tobytes()


def fill_trajectory_point(msg: JointTrajectoryPoint, q: np.ndarray, v: np.ndarray,
                          a: np.ndarray | None = None) -> JointTrajectoryPoint:
    """Write q, v (and a) (6,) into a (reused) JointTrajectoryPoint."""
    msg.positions = np.asarray(q, dtype=float).tolist()
    msg.velocities = np.asarray(v, dtype=float).tolist()
    if a is not None:
        msg.accelerations = np.asarray(a, dtype=float).tolist()
    return msg


def matrix_from_pose(msg: Pose, norm_tolerance: float = UNIT_QUATERNION_TOLERANCE,
                     field: str = "pose") -> np.ndarray:
    """X (4, 4) of a geometry_msgs/Pose (quaternion xyzw, renormalised).

    A NaN/inf or a quaternion whose norm is off 1 by more than ``norm_tolerance`` is an
    error.
    """
    return matrix_from_floats(pose_floats(msg), norm_tolerance, field)


def pose_floats(msg: Pose) -> tuple[float, ...]:
    """(x, y, z, qx, qy, qz, qw) of a geometry_msgs/Pose."""
    p, o = msg.position, msg.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def fill_pose_floats(msg: Pose, values: Sequence[float]) -> Pose:
    """Write (x, y, z, qx, qy, qz, qw) into an existing geometry_msgs/Pose; returns it."""
    p, o = msg.position, msg.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = values
    return msg


def matrix_from_floats(values: Sequence[float],
                       norm_tolerance: float = UNIT_QUATERNION_TOLERANCE,
                       field: str = "pose") -> np.ndarray:
    """:func:`matrix_from_pose` of a pose's (x, y, z, qx, qy, qz, qw)."""
    try:
        return pose_from_floats(*values, norm_tolerance)
    except InvalidQuaternionError as exc:
        raise MessageConversionError(f"{field}.orientation", str(exc)) from None
    except InvalidPoseError:
        raise MessageConversionError(field, "contains NaN or infinity") from None


def pose_from_matrix(X: np.ndarray) -> Pose:
    """geometry_msgs/Pose of X (4, 4) (quaternion xyzw with w >= 0)."""
    return fill_pose(Pose(), X)


def fill_pose(msg: Pose, X: np.ndarray) -> Pose:
    """Write X (4, 4) into an existing geometry_msgs/Pose (no new messages); returns it."""
    return fill_pose_floats(msg, position_quaternion_floats(X))


def point_to_array(msg: Point, field: str = "point") -> np.ndarray:
    """(3,) of a geometry_msgs/Point; NaN/inf is an error."""
    p = np.array([msg.x, msg.y, msg.z])
    if not np.isfinite(p).all():
        raise MessageConversionError(field, "contains NaN or infinity")
    return p


def status_values(msg: DiagnosticArray) -> dict[str, str]:
    """The key/value pairs of a node's status (its DiagnosticArray's first status, as
    sim_robot and the bridge publish theirs)."""
    return {kv.key: kv.value for kv in msg.status[0].values}
