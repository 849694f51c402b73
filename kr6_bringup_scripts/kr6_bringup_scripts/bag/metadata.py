"""Bag QoS and metadata: what rosbag2's MCAP storage stores besides the messages (no rclpy).

- header profile ``ros2``; channels with message encoding ``cdr`` and metadata
  ``offered_qos_profiles`` (YAML, rosbag2 metadata version 9: enum names; older
  versions' integers are read, too) and ``topic_type_hash`` (RIHS01);
- a ``rosbag2`` metadata record with ``serialized_metadata`` (the bag's metadata YAML,
  :func:`rosbag2_metadata`);
- file naming: ``run.mcap``, its splits ``run_0.mcap``, ``run_1.mcap``, ... and the
  recorder's ``run.mcap.summary.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"

#: RMW_DURATION_INFINITE (ns): what rmw reports for an unset deadline/lifespan/lease.
DURATION_INFINITE_NS = 9223372036854775807

# rmw enum values (rosbag2 metadata version <= 8 stored these integers).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node",
               3: "manual_by_topic", 4: "unknown", 5: "best_available"}



class BagError(RuntimeError):
    """A bag cannot be written, read or repaired; the message says which file and why."""


# --------------------------------------------------------------------------- QoS


@dataclass(frozen=True)
class OfferedQos:
    """A publisher's offered QoS as rosbag2 stores it (policy names as rmw spells them).

    Durations in ns; :data:`DURATION_INFINITE_NS` means unset. ``depth`` 0 and history
    ``unknown`` are what DDS discovery reports for a remote publisher.
    """

    history: str = "keep_last"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = DURATION_INFINITE_NS
    lifespan_ns: int = DURATION_INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = DURATION_INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict[str, Any]:
        """The YAML mapping of rosbag2 metadata version 9."""
        def duration(ns: int) -> dict[str, int]:
            sec, nsec = divmod(int(ns), 10**9)
            return {"sec": sec, "nsec": nsec}
        return {"history": self.history, "depth": int(self.depth),
                "reliability": self.reliability, "durability": self.durability,
                "deadline": duration(self.deadline_ns), "lifespan": duration(self.lifespan_ns),
                "liveliness": self.liveliness,
                "liveliness_lease_duration": duration(self.liveliness_lease_duration_ns),
                "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions)}

    @classmethod
    def from_dict(cls, entry: dict[str, Any]) -> "OfferedQos":
        """Parse one profile of either metadata version (enum names or integers)."""
        def name(value: Any, table: dict[int, str]) -> str:
            if isinstance(value, bool):
                raise BagError(f"bad QoS policy value {value!r}")
            if isinstance(value, int):
                return table.get(value, "unknown")
            return str(value).lower()

        def duration(value: Any) -> int:
            if not isinstance(value, dict):
                return DURATION_INFINITE_NS
            ns = int(value.get("sec", 0)) * 10**9 + int(value.get("nsec", 0))
            # Foxy-era "infinite" values (rosbag2_storage/qos.cpp) mean unset, too.
            return DURATION_INFINITE_NS if ns >= 0x7FFFFFFF * 10**9 else ns

        return cls(history=name(entry.get("history", 1), _HISTORY),
                   depth=int(entry.get("depth", 0) or 0),
                   reliability=name(entry.get("reliability", 1), _RELIABILITY),
                   durability=name(entry.get("durability", 2), _DURABILITY),
                   deadline_ns=duration(entry.get("deadline")),
                   lifespan_ns=duration(entry.get("lifespan")),
                   liveliness=name(entry.get("liveliness", 1), _LIVELINESS),
                   liveliness_lease_duration_ns=duration(entry.get("liveliness_lease_duration")),
                   avoid_ros_namespace_conventions=bool(
                       entry.get("avoid_ros_namespace_conventions", False)))


#: What tf2_ros broadcasters offer (used for the /tf and /tf_static the recorder computes).
TF_QOS = OfferedQos(history="keep_last", depth=100)
TF_STATIC_QOS = OfferedQos(history="keep_last", depth=1, durability="transient_local")


def qos_profiles_yaml(profiles: Iterable[OfferedQos]) -> str:
    """``offered_qos_profiles`` channel metadata, formatted as yaml-cpp dumps it."""
    lines = []
    for qos in profiles:
        entry = qos.as_dict()
        first = True
        for key, value in entry.items():
            prefix = "- " if first else "  "
            first = False
            if isinstance(value, dict):
                lines.append(f"{prefix}{key}:")
                lines += [f"    {k}: {v}" for k, v in value.items()]
            elif isinstance(value, bool):
                lines.append(f"{prefix}{key}: {'true' if value else 'false'}")
            else:
                lines.append(f"{prefix}{key}: {value}")
    return "\n".join(lines) if lines else "[]"


def parse_qos_profiles(text: str | list | None) -> list[OfferedQos]:
    """Channel metadata ``offered_qos_profiles`` (YAML text or a parsed list) -> profiles."""
    if not text:
        return []
    try:
        entries = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        raise BagError(f"offered_qos_profiles is not YAML: {exc}") from None
    if not entries:
        return []
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise BagError(f"offered_qos_profiles is not a list of profiles: {text!r}")
    return [OfferedQos.from_dict(e) for e in entries]


# --------------------------------------------------------------------------- topics


@dataclass(frozen=True)
class TopicSpec:
    """One topic to record: ``type`` like ``sensor_msgs/msg/JointState``.

    ``offered_qos`` are the QoS profiles its publishers offered (channel metadata);
    ``type_hash`` is the RIHS01 hash ('' -> looked up in the type description).
    """

    name: str
    type: str
    offered_qos: tuple[OfferedQos, ...] = ()
    type_hash: str = ""

    @property
    def latched(self) -> bool:
        """Transient local: every publisher keeps its last message for late joiners."""
        return bool(self.offered_qos) and all(q.durability == "transient_local"
                                              for q in self.offered_qos)



# --------------------------------------------------------------------------- naming


def bag_path(path: str | Path) -> Path:
    """The bag file name: ``path`` with ``.mcap`` appended unless it has it."""
    path = Path(path)
    return path if path.suffix == ".mcap" else path.with_name(path.name + ".mcap")


def split_path(base: Path, index: int) -> Path:
    """``run.mcap`` -> ``run_<index>.mcap`` (rosbag2's split naming)."""
    return base.with_name(f"{base.stem}_{index}{base.suffix}")


def summary_path(base: Path) -> Path:
    """``run.mcap`` -> ``run.mcap.summary.json`` (per-topic counts and drops)."""
    return base.with_name(base.name + ".summary.json")


# --------------------------------------------------------------------------- rosbag2 metadata


@dataclass
class FileInfo:
    """What one bag file holds (for the rosbag2 metadata)."""

    path: Path
    start_ns: int = 0
    end_ns: int = 0
    message_count: int = 0
    topic_counts: dict[str, int] = field(default_factory=dict)


def rosbag2_metadata(files: Sequence[FileInfo], topics: dict[str, TopicSpec],
                     compression: str = "") -> dict[str, Any]:
    """``rosbag2_bagfile_information`` (version 9) for ``files``: a rosbag2 ``BagMetadata``."""
    counts: dict[str, int] = {}
    for info in files:
        for name, n in info.topic_counts.items():
            counts[name] = counts.get(name, 0) + n
    with_messages = [f for f in files if f.message_count]
    start = min((f.start_ns for f in with_messages), default=0)
    end = max((f.end_ns for f in with_messages), default=0)
    topic_entries = []
    for name, spec in topics.items():
        topic_entries.append({
            "topic_metadata": {
                "name": name, "type": spec.type, "serialization_format": MESSAGE_ENCODING,
                "offered_qos_profiles": [q.as_dict() for q in spec.offered_qos],
                "type_description_hash": spec.type_hash},
            "message_count": counts.get(name, 0)})
    return {
        "version": ROSBAG2_METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": topic_entries,
        "compression_format": compression,
        "compression_mode": "",
        "relative_file_paths": [f.path.name for f in files],
        "files": [{"path": f.path.name,
                   "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                   "duration": {"nanoseconds": f.end_ns - f.start_ns},
                   "message_count": f.message_count} for f in files],
        "custom_data": {},
        "ros_distro": ROS_DISTRO,
    }


def dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)

