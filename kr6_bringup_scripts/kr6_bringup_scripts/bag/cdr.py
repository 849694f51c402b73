"""CDR bytes of ROS messages: exact serialized length and header stamps (no rclpy at import)."""

from __future__ import annotations

import struct
from typing import Any

from kr6_bringup_scripts.bag.metadata import BagError


def header_stamp_ns(data: bytes) -> int | None:
    """Stamp (ns) of a CDR message whose first field is a ``std_msgs/Header``."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nanosec


# --------------------------------------------------------------------------- serializing

_CDR_SIZES = {"boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2,
              "uint16": 2, "wchar": 2, "float": 4, "int32": 4, "uint32": 4, "double": 8,
              "int64": 8, "uint64": 8, "long double": 16}


def _align(offset: int, size: int) -> int:
    size = min(size, 8)
    return (offset + size - 1) // size * size


def _cdr_value_end(slot: Any, value: Any, offset: int) -> int:
    from rosidl_parser import definition as d
    if isinstance(slot, d.BasicType):
        size = _CDR_SIZES[slot.typename]
        return _align(offset, size) + size
    if isinstance(slot, d.AbstractString):
        return _align(offset, 4) + 4 + len(value.encode("utf-8")) + 1
    if isinstance(slot, d.AbstractWString):
        return _align(offset, 4) + 4 + 4 * len(value)
    if isinstance(slot, d.NamespacedType):
        return _cdr_struct_end(value, offset)
    if isinstance(slot, d.AbstractNestedType):
        if isinstance(slot, d.AbstractSequence):
            offset = _align(offset, 4) + 4
        element = slot.value_type
        if isinstance(element, d.BasicType):
            if len(value) == 0:
                return offset
            size = _CDR_SIZES[element.typename]
            return _align(offset, size) + size * len(value)
        for item in value:
            offset = _cdr_value_end(element, item, offset)
        return offset
    raise TypeError(f"unsupported field type {slot!r}")


def _cdr_struct_end(msg: Any, offset: int) -> int:
    slots = type(msg).SLOT_TYPES
    if not slots:
        return offset + 1       # an empty message carries one dummy uint8
    for name, slot in zip(msg.get_fields_and_field_types(), slots):
        offset = _cdr_value_end(slot, getattr(msg, name), offset)
    return offset


def cdr_length(msg: Any) -> int:
    """Exact XCDR1 length (bytes, 4-byte encapsulation header included) of a ROS message."""
    return 4 + _cdr_struct_end(msg, 0)


def serialize(msg: Any, length: int | None = None) -> bytes:
    """CDR bytes of ``msg`` by rclpy's serializer, cut to the exact length.

    ``rclpy.serialization.serialize_message`` returns Fast DDS's *estimated* size, with
    uninitialised bytes after the message; strict readers (rosbags) reject those.
    ``length`` (:func:`cdr_length`, ~0.1 ms to compute) may be passed when known. Raises
    :class:`BagError` when the exact length cannot be computed or exceeds what rclpy
    wrote (the bytes would be rejected by strict readers).
    """
    from rclpy.serialization import serialize_message
    data = serialize_message(msg)
    if length is None:
        try:
            length = cdr_length(msg)
        except (TypeError, KeyError, AttributeError) as exc:
            raise BagError(f"cannot compute the CDR length of a {type(msg).__name__}: "
                           f"{exc!r}") from None
    if length > len(data):
        raise BagError(f"CDR length {length} of a {type(msg).__name__} exceeds the "
                       f"{len(data)} bytes rclpy serialized")
    return data[:length]

