"""Pure bag-writing core: ROS 2 MCAP files as rosbag2's MCAP storage writes them.

No rclpy here: messages come in as CDR bytes (from ``raw=True`` subscriptions or
``rclpy.serialization.serialize_message``) with their times in ns since the Unix epoch
(system clock): ``log_time`` = receive time, ``publish_time`` = DDS source time.

File layout (what rosbag2_storage_mcap writes, Jazzy):

- header profile ``ros2``; schemas ``ros2msg`` with the full definition text
  (:mod:`kr6_bringup_scripts.bag.definitions`); channels with message encoding ``cdr``
  and metadata ``offered_qos_profiles`` (YAML, rosbag2 metadata version 9: enum names)
  and ``topic_type_hash`` (RIHS01);
- a ``rosbag2`` metadata record with ``serialized_metadata`` (the bag's metadata YAML)
  when each file opens (so a crashed file still carries ``ros_distro``) and again at its
  end, then the summary section (schemas, channels, statistics, chunk and message
  indexes);
- a type whose definition cannot be found gets a schema with empty encoding and empty
  text (rosbag2's ``empty_message_definition_for``), never ``ros2msg`` with no text; it
  is logged and listed in :attr:`BagWriter.missing_definitions`.

Ordering and crash safety: :meth:`BagWriter.write` queues a message; :meth:`BagWriter.tick`
writes every queued message older than ``reorder_window_s`` in ``log_time`` order across
channels, and closes the chunk in progress once it is ``chunk_interval_s`` old (flush to
the OS, then ``fsync`` off the caller's thread). A process killed with SIGKILL therefore
leaves every chunk older than ``reorder_window_s + chunk_interval_s`` (< 1 s) intact;
``./kr6 bag recover`` (:mod:`kr6_bringup_scripts.bag.tools`) rewrites such a file whole.

Splits (``split_size_bytes`` / ``split_duration_s``): ``run.mcap`` becomes ``run_0.mcap``,
``run_1.mcap``, ... (rosbag2 style); the last messages of latched (transient-local)
topics are written again at the start of every split, with the split's first log time
(so each split reports its own start and duration) and their original publish time.
"""

from __future__ import annotations

import heapq
import logging
import os
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable

from mcap import __version__ as MCAP_VERSION
from mcap.writer import CompressionType, Writer

from kr6_bringup_scripts.bag.definitions import (MessageDefinition, MessageDefinitionError,
                                                 MessageDefinitions, canonical_type_name)
from kr6_bringup_scripts.bag.metadata import (MESSAGE_ENCODING, PROFILE, BagError, FileInfo,
                                              TopicSpec, bag_path, dump_yaml,
                                              qos_profiles_yaml, rosbag2_metadata, split_path)

LIBRARY = f"kr6_record 0.1.0 (mcap-python {MCAP_VERSION})"

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}

_LOG = logging.getLogger(__name__)


@dataclass
class TopicStats:
    """Per-topic counters of a recording (messages, not records: repeats excluded)."""

    type: str
    count: int = 0
    bytes: int = 0
    late: int = 0            # written after a newer message (beyond the reorder window)
    first_log_time: int = 0
    last_log_time: int = 0


class GapDetector:
    """Counts lost messages of one topic from publication sequence numbers and stamps.

    :attr:`lost`: gaps in the DDS publication sequence number, exact while the topic has
    one writer. rclpy's message info carries no writer id, so the sequences of several
    writers (``/tf`` of several namespaced robots, a restarted node) cannot be told
    apart: from the first sign of a second writer (``single_publisher`` False, as
    discovery says, or a sequence number that does not increase) the count is ``None``
    (unknown), and a jump counted just before it is withdrawn (a jump only counts once
    the next number continues upward: the interleaved sequence of a second writer not yet
    discovered would otherwise read as thousands of drops). ``stamp_gaps``: for a
    periodic stream stamped with ``std_msgs/Header`` and one writer, missing periods,
    where the period is the median of the first :attr:`WARMUP` stamp differences (a gap
    is > 1.5 periods). A stream whose first differences are not within +-20 % of their
    median (10th to 90th percentile) is not periodic and gets no stamp check.
    """

    WARMUP = 20

    def __init__(self) -> None:
        self.stamp_gaps = 0
        self.several_writers = False
        self._drops = 0
        self._pending = 0
        self._last_seq: int | None = None
        self._last_stamp: int | None = None
        self._diffs: list[int] = []
        self._period: int | None = None

    @property
    def lost(self) -> int | None:
        """Sequence numbers never received; None when several writers made it unknown."""
        return None if self.several_writers else self._drops + self._pending

    def observe(self, sequence: int | None, stamp_ns: int | None,
                single_publisher: bool = True) -> None:
        if self.several_writers:
            return
        if not single_publisher or (sequence and self._last_seq is not None
                                    and sequence <= self._last_seq):
            self.several_writers = True
            return
        if sequence:
            if self._last_seq is not None:
                self._drops += self._pending
                self._pending = sequence - self._last_seq - 1
            self._last_seq = sequence
        if stamp_ns is None:
            return
        last, self._last_stamp = self._last_stamp, stamp_ns
        if last is None or stamp_ns <= last:
            return
        dt = stamp_ns - last
        if self._period is None:
            self._diffs.append(dt)
            if len(self._diffs) >= self.WARMUP:
                diffs = sorted(self._diffs)
                n, median = len(diffs), diffs[len(diffs) // 2]
                low, high = diffs[n // 10], diffs[(9 * n) // 10]
                self._period = median if 5 * low >= 4 * median and 5 * high <= 6 * median \
                    else 0
            return
        if self._period and dt * 2 > 3 * self._period:
            self.stamp_gaps += int(round(dt / self._period)) - 1


# --------------------------------------------------------------------------- writer


@dataclass
class _OpenFile:
    info: FileInfo
    stream: IO[bytes]
    mcap: Writer
    schema_ids: dict[str, int] = field(default_factory=dict)
    channel_ids: dict[int, int] = field(default_factory=dict)   # topic id -> channel id
    pending_bytes: int = 0        # uncompressed message bytes since the last chunk close
    pending_messages: int = 0
    fresh_start_ns: int | None = None   # first message not repeated from an earlier split


class BagWriter:
    """Writes ROS 2 MCAP bag files from CDR bytes; see the module docstring.

    ``path``: the bag (``.mcap`` appended if missing); with splitting the files are
    ``<stem>_0.mcap``, ``<stem>_1.mcap``, ... ``clock`` gives "now" in ns (system clock)
    when :meth:`tick` is called without one.
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd",
                 chunk_size: int = 1024 * 1024, chunk_interval_s: float = 0.5,
                 reorder_window_s: float = 0.1, split_size_bytes: int | None = None,
                 split_duration_s: float | None = None,
                 definitions: MessageDefinitions | None = None, fsync: bool = True,
                 clock: Callable[[], int] = time.time_ns) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression '{compression}' is not one of {sorted(COMPRESSIONS)}")
        if split_size_bytes is not None and split_size_bytes <= 0:
            raise BagError("split size must be positive")
        if split_duration_s is not None and split_duration_s <= 0:
            raise BagError("split duration must be positive")
        self.base = bag_path(path)
        self.compression = compression
        self._chunk_size = int(chunk_size)
        self._chunk_interval_ns = int(chunk_interval_s * 1e9)
        self._window_ns = int(reorder_window_s * 1e9)
        self._split_size = split_size_bytes
        self._split_duration_ns = None if split_duration_s is None else int(split_duration_s * 1e9)
        self._splitting = split_size_bytes is not None or split_duration_s is not None
        self._definitions = definitions or MessageDefinitions()
        self._fsync = fsync
        self._clock = clock
        self.topics: list[TopicSpec] = []
        self._topic_ids: dict[str, int] = {}
        self._schemas: dict[str, MessageDefinition] = {}
        #: Types recorded without a definition (schema encoding ''): type -> reason.
        self.missing_definitions: dict[str, str] = {}
        self.stats: dict[str, TopicStats] = {}
        self._queue: list[tuple[int, int, int, bytes, int, int]] = []
        self._counter = 0
        self._last_log_time = 0
        self._latched: dict[int, deque] = {}
        self.files: list[FileInfo] = []
        self._file: _OpenFile | None = None
        self._now = clock()                 # "now" of the current tick (ns)
        self._chunk_opened_ns = self._now   # when the chunk in progress got its first message
        self._fsync_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bag-fsync") \
            if fsync else None
        self._fsync_future: Future | None = None
        self.closed = False
        self.base.parent.mkdir(parents=True, exist_ok=True)
        self._open_next()

    # ----------------------------------------------------------------- topics

    def add_topic(self, spec: TopicSpec, definition: MessageDefinition | None = None) -> int:
        """Register a topic (idempotent for the same name and type); returns its id.

        The schema is the full ``ros2msg`` definition (looked up unless given); a type
        without a findable definition is still recorded, with an empty schema (encoding
        and text, as rosbag2), logged and listed in :attr:`missing_definitions`.
        """
        try:
            type_name = canonical_type_name(spec.type)
        except MessageDefinitionError as exc:
            raise BagError(f"topic {spec.name}: {exc}") from None
        spec = TopicSpec(spec.name, type_name, tuple(spec.offered_qos), spec.type_hash)
        if spec.name in self._topic_ids:
            topic_id = self._topic_ids[spec.name]
            if self.topics[topic_id].type != spec.type:
                raise BagError(f"topic {spec.name} is already recorded as "
                               f"{self.topics[topic_id].type}, not {spec.type}")
            return topic_id
        if spec.type not in self._schemas:
            if definition is None:
                try:
                    definition = self._definitions.get(spec.type)
                except MessageDefinitionError as exc:
                    definition = MessageDefinition(spec.type, "", encoding="")
                    self.missing_definitions[spec.type] = str(exc)
                    _LOG.warning("%s: recording %s [%s] without a message definition "
                                 "(empty schema): %s", self.base, spec.name, spec.type, exc)
            self._schemas[spec.type] = definition
        if not spec.type_hash:
            spec = TopicSpec(spec.name, spec.type, spec.offered_qos,
                             self._schemas[spec.type].type_hash)
        topic_id = len(self.topics)
        self.topics.append(spec)
        self._topic_ids[spec.name] = topic_id
        self.stats[spec.name] = TopicStats(type=spec.type)
        if spec.latched:
            self._latched[topic_id] = deque(maxlen=1)
        if self._file is not None:
            self._register(self._file, topic_id)
        return topic_id

    def topic_id(self, name: str) -> int | None:
        return self._topic_ids.get(name)

    def set_latched_depth(self, topic_id: int, depth: int) -> None:
        """Keep the last ``depth`` messages of a latched topic for every split (>= 1)."""
        old = self._latched.get(topic_id)
        if old is not None and old.maxlen != max(1, depth):
            self._latched[topic_id] = deque(old, maxlen=max(1, depth))

    def _register(self, out: _OpenFile, topic_id: int) -> None:
        spec = self.topics[topic_id]
        if spec.type not in out.schema_ids:
            definition = self._schemas[spec.type]
            out.schema_ids[spec.type] = out.mcap.register_schema(
                name=spec.type, encoding=definition.encoding,
                data=definition.text.encode("utf-8"))
        out.channel_ids[topic_id] = out.mcap.register_channel(
            topic=spec.name, message_encoding=MESSAGE_ENCODING,
            schema_id=out.schema_ids[spec.type],
            metadata={"offered_qos_profiles": qos_profiles_yaml(spec.offered_qos),
                      "topic_type_hash": spec.type_hash})

    # ----------------------------------------------------------------- messages

    def write(self, topic_id: int, data: bytes, log_time: int, publish_time: int = 0,
              sequence: int = 0) -> None:
        """Queue one message (CDR bytes; times in ns); written by :meth:`tick`/:meth:`close`."""
        if self.closed:
            raise BagError(f"{self.base}: bag is closed")
        self._counter += 1
        heapq.heappush(self._queue, (log_time, self._counter, topic_id, data,
                                     publish_time or log_time, sequence & 0xFFFFFFFF))

    def tick(self, now_ns: int | None = None) -> None:
        """Write queued messages older than the reorder window; close an old chunk."""
        if self.closed:
            return
        now = self._clock() if now_ns is None else now_ns
        self._now = now
        horizon = now - self._window_ns
        queue = self._queue
        while queue and queue[0][0] <= horizon:
            self._emit(*heapq.heappop(queue))
        out = self._file
        if out is not None and out.pending_messages and \
                now - self._chunk_opened_ns >= self._chunk_interval_ns:
            self._close_chunk(out)

    def _emit(self, log_time: int, _counter: int, topic_id: int, data: bytes,
              publish_time: int, sequence: int) -> None:
        out = self._file
        assert out is not None
        if out.fresh_start_ns is None:
            out.fresh_start_ns = log_time
        elif self._must_split(out, log_time):
            self._rotate(log_time)
            out = self._file
            assert out is not None
            out.fresh_start_ns = log_time
        spec = self.topics[topic_id]
        stats = self.stats[spec.name]
        if log_time < self._last_log_time:
            stats.late += 1
        else:
            self._last_log_time = log_time
        self._add(out, topic_id, data, log_time, publish_time, sequence)
        stats.count += 1
        stats.bytes += len(data)
        if not stats.first_log_time:
            stats.first_log_time = log_time
        stats.last_log_time = max(stats.last_log_time, log_time)
        latched = self._latched.get(topic_id)
        if latched is not None:
            latched.append((log_time, data, publish_time, sequence))

    def _add(self, out: _OpenFile, topic_id: int, data: bytes, log_time: int,
             publish_time: int, sequence: int) -> None:
        if not out.pending_messages:
            self._chunk_opened_ns = self._now
        out.mcap.add_message(channel_id=out.channel_ids[topic_id], log_time=log_time,
                             data=data, publish_time=publish_time, sequence=sequence)
        info = out.info
        if not info.message_count:
            info.start_ns = info.end_ns = log_time
        else:
            info.start_ns = min(info.start_ns, log_time)
            info.end_ns = max(info.end_ns, log_time)
        info.message_count += 1
        name = self.topics[topic_id].name
        info.topic_counts[name] = info.topic_counts.get(name, 0) + 1
        out.pending_bytes += len(data) + 31
        out.pending_messages += 1
        if out.pending_bytes > self._chunk_size:
            self._close_chunk(out)

    def _must_split(self, out: _OpenFile, log_time: int) -> bool:
        assert out.fresh_start_ns is not None
        if self._split_duration_ns is not None and \
                log_time - out.fresh_start_ns >= self._split_duration_ns:
            return True
        if self._split_size is not None and \
                out.stream.tell() + out.pending_bytes >= self._split_size:
            return True
        return False

    def _close_chunk(self, out: _OpenFile) -> None:
        out.mcap.flush()          # finalizes the chunk in progress and flushes the stream
        out.pending_bytes = 0
        out.pending_messages = 0
        if self._fsync_pool is not None and (self._fsync_future is None
                                             or self._fsync_future.done()):
            self._fsync_future = self._fsync_pool.submit(_fsync_quietly, out.stream.fileno())

    # ----------------------------------------------------------------- files

    def _open_next(self, start_ns: int | None = None) -> None:
        """Open the next file; latched messages are repeated at ``start_ns`` (the first
        log time of the split; their publish time stays the original)."""
        index = len(self.files)
        path = split_path(self.base, index) if self._splitting else self.base
        try:
            stream = open(path, "wb")
        except OSError as exc:
            raise BagError(f"cannot create {path}: {exc}") from None
        # Chunks are closed here (by size and age); mcap's own size limit is a backstop.
        writer = Writer(stream, chunk_size=2 * self._chunk_size,
                        compression=COMPRESSIONS[self.compression])
        writer.start(profile=PROFILE, library=LIBRARY)
        out = _OpenFile(FileInfo(path), stream, writer)
        self.files.append(out.info)
        self._file = out
        for topic_id in range(len(self.topics)):
            self._register(out, topic_id)
        self._write_rosbag2_metadata(out)
        for topic_id, latched in self._latched.items():
            for log_time, data, publish_time, sequence in latched:
                self._add(out, topic_id, data, log_time if start_ns is None else start_ns,
                          publish_time, sequence)
        stream.flush()

    def _write_rosbag2_metadata(self, out: _OpenFile) -> None:
        topics = {spec.name: spec for spec in self.topics}
        out.mcap.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(
            rosbag2_metadata([out.info], topics, ""))})

    def _finish_file(self) -> None:
        out, self._file = self._file, None
        if out is None:
            return
        try:
            out.mcap.flush()
            self._write_rosbag2_metadata(out)
            out.mcap.finish()
            out.stream.flush()
            self._wait_fsync()
            if self._fsync:
                os.fsync(out.stream.fileno())
        finally:
            out.stream.close()

    def _rotate(self, start_ns: int) -> None:
        self._finish_file()
        self._open_next(start_ns)

    def _wait_fsync(self) -> None:
        if self._fsync_future is not None:
            self._fsync_future.result()
            self._fsync_future = None

    @property
    def paths(self) -> list[Path]:
        return [f.path for f in self.files]

    @property
    def queued(self) -> int:
        """Messages waiting for the reorder window."""
        return len(self._queue)

    def close(self) -> list[FileInfo]:
        """Write every queued message, the metadata, summary and index; idempotent."""
        if self.closed:
            return self.files
        try:
            while self._queue:
                self._emit(*heapq.heappop(self._queue))
        finally:
            self.closed = True
            try:
                self._finish_file()
            finally:
                if self._fsync_pool is not None:
                    self._fsync_pool.shutdown(wait=True)
        return self.files

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fsync_quietly(fd: int) -> None:
    try:
        os.fsync(fd)
    except OSError:
        pass        # the file was closed meanwhile: close() fsyncs it itself
