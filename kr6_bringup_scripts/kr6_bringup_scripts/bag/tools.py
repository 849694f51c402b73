"""Bag tools (no rclpy): read, inspect, recover and index ROS 2 MCAP bags.

Command line (also ``./kr6 bag ...``)::

    python -m kr6_bringup_scripts.bag.tools info BAG...            # like `ros2 bag info`
    python -m kr6_bringup_scripts.bag.tools recover FILE [-o OUT] [--in-place]
    python -m kr6_bringup_scripts.bag.tools reindex DIR            # write DIR/metadata.yaml

``BAG`` is a ``.mcap`` file, a split set's base name (``run.mcap`` for ``run_0.mcap``,
``run_1.mcap``, ...) or a directory of ``.mcap`` files. ``recover`` stream-reads every
intact chunk of an unfinished file (recorder killed, disk full) and writes a new
complete file with summary and index (``run.mcap`` -> ``run.recovered.mcap`` unless
``-o``; ``--in-place`` keeps the original as ``run.mcap.orig``). ``reindex`` writes the
rosbag2 ``metadata.yaml`` that makes a directory of MCAP files a rosbag2 bag (what
`ros2 bag reindex` does), e.g. for ``rosbags.highlevel.AnyReader``.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from kr6_bringup_scripts.bag.definitions import MessageDefinition
from kr6_bringup_scripts.bag.metadata import (BagError, FileInfo, TopicSpec, dump_yaml,
                                              parse_qos_profiles, rosbag2_metadata)
from kr6_bringup_scripts.bag.writer import BagWriter

_SPLIT_INDEX = re.compile(r"_(\d+)$")


# --------------------------------------------------------------------------- finding files


def find_bag_files(path: str | Path) -> list[Path]:
    """The MCAP files of a bag, in recording order; raises BagError if there are none.

    ``path`` is a file, a split set's base name (``run.mcap`` -> ``run_0.mcap``, ...)
    or a directory (its ``*.mcap`` files, split index order).
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(path.glob("*.mcap"), key=_split_key)
    else:
        base = path if path.suffix == ".mcap" else path.with_name(path.name + ".mcap")
        if base.is_file():
            return [base]
        pattern = re.compile(re.escape(base.stem) + r"_(\d+)\.mcap$")
        files = sorted((p for p in base.parent.glob(f"{base.stem}_*.mcap")
                        if pattern.match(p.name)), key=_split_key)
    if not files:
        raise BagError(f"no bag at {path}")
    return files


def _split_key(path: Path) -> tuple[str, int]:
    match = _SPLIT_INDEX.search(path.stem)
    if match:
        return path.stem[:match.start()], int(match.group(1))
    return path.stem, -1


# --------------------------------------------------------------------------- reading


@dataclass
class StreamScan:
    """What a streaming read of one file found (no summary section needed)."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: int = 0
    complete: bool = False        # reached the footer
    error: str = ""               # why the read stopped early ('' if complete)


def stream_records(path: Path, scan: StreamScan) -> Iterator[Message]:
    """Messages of ``path`` in file order, read record by record; stops at the first
    truncated or corrupt record (``scan.error`` says why), never raises on bad data."""
    try:
        handle = open(path, "rb")
    except OSError as exc:
        raise BagError(f"cannot open {path}: {exc}") from None
    with handle:
        reader = StreamReader(handle, validate_crcs=True)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                scan.complete = True
                return
            except Exception as exc:   # noqa: BLE001 -- any decoding failure ends the data
                scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                return
            if isinstance(record, Message):
                if record.channel_id in scan.channels:
                    scan.messages += 1
                    yield record
            elif isinstance(record, Channel):
                scan.channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                scan.schemas.setdefault(record.id, record)
            elif isinstance(record, Header):
                scan.header = record
            elif isinstance(record, Metadata):
                scan.metadata.append(record)


def read_summary(path: Path):
    """The summary section of ``path`` (``mcap.summary.Summary``), or None if unfinished."""
    try:
        with open(path, "rb") as handle:
            summary = make_reader(handle).get_summary()
    except OSError as exc:
        raise BagError(f"cannot open {path}: {exc}") from None
    except Exception:      # noqa: BLE001 -- truncated file: no footer, no summary
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary


def iter_messages(path: Path, topics: Sequence[str] | None = None, start_ns: int | None = None
                  ) -> Iterator[tuple[Channel, Schema | None, Message]]:
    """(channel, schema, message) of one file in log_time order, from ``start_ns`` on
    (file order if the file has no index: an unfinished recording, whose messages are in
    log_time order anyway)."""
    wanted = None if topics is None else set(topics)
    if read_summary(path) is not None:
        with open(path, "rb") as handle:
            reader = make_reader(handle)
            for schema, channel, message in reader.iter_messages(
                    topics=topics, start_time=start_ns, log_time_order=True):
                yield channel, schema, message
        return
    scan = StreamScan(path)
    for message in stream_records(path, scan):
        if start_ns is not None and message.log_time < start_ns:
            continue
        channel = scan.channels[message.channel_id]
        if wanted is None or channel.topic in wanted:
            yield channel, scan.schemas.get(channel.schema_id), message


def topic_spec(channel: Channel, schema: Schema | None) -> TopicSpec:
    """The TopicSpec a channel was written from (name, type, offered QoS, type hash)."""
    metadata = channel.metadata or {}
    try:
        qos = tuple(parse_qos_profiles(metadata.get("offered_qos_profiles", "")))
    except BagError:
        qos = ()
    return TopicSpec(channel.topic, schema.name if schema else "", qos,
                     metadata.get("topic_type_hash", ""))


# --------------------------------------------------------------------------- info


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    latched: bool = False


@dataclass
class BagInfo:
    """What ``info`` reports: times in ns since the epoch."""

    files: list[Path]
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    size_bytes: int
    compression: str
    unfinished: list[Path] = field(default_factory=list)
    library: str = ""
    profile: str = ""

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9


def file_info(path: Path) -> tuple[FileInfo, dict[str, TopicSpec], str, bool, str, str]:
    """(FileInfo, topic specs, compression, complete, library, profile) of one file."""
    summary = read_summary(path)
    topics: dict[str, TopicSpec] = {}
    info = FileInfo(path)
    if summary is not None:
        stats = summary.statistics
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            topics.setdefault(channel.topic, topic_spec(channel, schema))
            count = stats.channel_message_counts.get(channel_id, 0)
            info.topic_counts[channel.topic] = info.topic_counts.get(channel.topic, 0) + count
        info.message_count = stats.message_count
        info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
        compression = next((c.compression for c in summary.chunk_indexes if c.compression), "")
        with open(path, "rb") as handle:
            header = make_reader(handle).get_header()
        return info, topics, compression, True, header.library, header.profile
    scan = StreamScan(path)
    for message in stream_records(path, scan):
        channel = scan.channels[message.channel_id]
        info.topic_counts[channel.topic] = info.topic_counts.get(channel.topic, 0) + 1
        if not info.message_count:
            info.start_ns = info.end_ns = message.log_time
        info.start_ns = min(info.start_ns, message.log_time)
        info.end_ns = max(info.end_ns, message.log_time)
        info.message_count += 1
    for channel in scan.channels.values():
        topics.setdefault(channel.topic, topic_spec(channel, scan.schemas.get(channel.schema_id)))
    header = scan.header
    return (info, topics, "unknown (no summary)", False, header.library if header else "",
            header.profile if header else "")


def bag_info(path: str | Path) -> BagInfo:
    """Topics, types, counts and times of a bag (a file, split set or directory)."""
    files = find_bag_files(path)
    topics: dict[str, TopicInfo] = {}
    infos, unfinished, compressions = [], [], set()
    library = profile = ""
    for file in files:
        info, specs, compression, complete, library, profile = file_info(file)
        infos.append(info)
        if not complete:
            unfinished.append(file)
        if compression:
            compressions.add(compression)
        for name, spec in specs.items():
            entry = topics.setdefault(name, TopicInfo(name, spec.type, 0, spec.latched))
            entry.count += info.topic_counts.get(name, 0)
    with_messages = [i for i in infos if i.message_count]
    return BagInfo(files=files, topics=dict(sorted(topics.items())),
                   message_count=sum(i.message_count for i in infos),
                   start_ns=min((i.start_ns for i in with_messages), default=0),
                   end_ns=max((i.end_ns for i in with_messages), default=0),
                   size_bytes=sum(f.stat().st_size for f in files),
                   compression=",".join(sorted(compressions)) or "none",
                   unfinished=unfinished, library=library, profile=profile)


def format_info(info: BagInfo) -> str:
    """``ros2 bag info``-like text."""
    import datetime

    def stamp(ns: int) -> str:
        when = datetime.datetime.fromtimestamp(ns * 1e-9, tz=datetime.timezone.utc)
        return f"{when:%Y-%m-%d %H:%M:%S.%f} UTC ({ns * 1e-9:.9f})"

    lines = [f"Files:             {', '.join(str(f) for f in info.files)}",
             f"Bag size:          {info.size_bytes / 2**20:.2f} MiB",
             "Storage id:        mcap",
             f"Profile/library:   {info.profile} / {info.library}",
             f"Chunk compression: {info.compression}",
             f"Duration:          {info.duration_s:.3f} s",
             f"Start:             {stamp(info.start_ns) if info.message_count else '-'}",
             f"End:               {stamp(info.end_ns) if info.message_count else '-'}",
             f"Messages:          {info.message_count}"]
    width = max((len(t.name) for t in info.topics.values()), default=0)
    for k, topic in enumerate(info.topics.values()):
        head = "Topic information: " if k == 0 else " " * 19
        latched = " | latched" if topic.latched else ""
        lines.append(f"{head}Topic: {topic.name:<{width}} | Type: {topic.type} | "
                     f"Count: {topic.count}{latched} | Serialization Format: cdr")
    for path in info.unfinished:
        lines.append(f"WARNING: {path} has no summary (unfinished recording): "
                     f"run `./kr6 bag recover {path}`")
    return "\n".join(lines)


# --------------------------------------------------------------------------- recover


@dataclass
class RecoverResult:
    """Outcome of :func:`recover`."""

    source: Path
    output: Path
    messages: int
    topics: dict[str, int]
    source_complete: bool
    stop_reason: str
    skipped: int = 0


def default_recovered_path(path: Path) -> Path:
    """``run.mcap`` -> ``run.recovered.mcap``."""
    return path.with_name(f"{path.stem}.recovered{path.suffix or '.mcap'}")


def recover(path: str | Path, output: str | Path | None = None,
            compression: str = "zstd", in_place: bool = False) -> RecoverResult:
    """Rewrite every intact message of ``path`` into a complete, indexed MCAP file.

    The schemas, channels (offered QoS, type hash) and times are kept. With
    ``in_place`` the original is renamed to ``<path>.orig`` and the result takes its name.
    """
    source = Path(path)
    if not source.is_file():
        raise BagError(f"no file {source}")
    if in_place:
        target = source
    else:
        target = Path(output) if output is not None else default_recovered_path(source)
        if target.resolve() == source.resolve():
            raise BagError("output would overwrite the input: use --in-place")
    tmp = target.with_name(f"{target.stem}.recovering.mcap")
    current = {"t": 0}
    writer = BagWriter(tmp, compression=compression, reorder_window_s=0.0, fsync=True,
                       clock=lambda: current["t"])
    scan = StreamScan(source)
    topic_ids: dict[int, int | None] = {}
    skipped = 0
    try:
        for message in stream_records(source, scan):
            topic_id = topic_ids.get(message.channel_id, -1)
            if topic_id == -1:
                topic_id = topic_ids[message.channel_id] = _add_channel(writer, scan,
                                                                       message.channel_id)
            if topic_id is None:
                skipped += 1
                continue
            current["t"] = message.log_time
            writer.write(topic_id, message.data, message.log_time, message.publish_time,
                         message.sequence)
            writer.tick(message.log_time)
        for channel_id in scan.channels:       # channels without messages stay listed
            if channel_id not in topic_ids:
                topic_ids[channel_id] = _add_channel(writer, scan, channel_id)
    finally:
        writer.close()
    counts = {name: s.count for name, s in writer.stats.items()}
    if in_place:
        source.rename(source.with_name(source.name + ".orig"))
    tmp.replace(target)
    return RecoverResult(source, target, sum(counts.values()), counts, scan.complete,
                         scan.error, skipped)


def _add_channel(writer: BagWriter, scan: StreamScan, channel_id: int) -> int | None:
    channel = scan.channels[channel_id]
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        return None
    spec = topic_spec(channel, schema)
    definition = MessageDefinition(schema.name, schema.data.decode("utf-8", "replace"),
                                   spec.type_hash, schema.encoding)
    try:
        return writer.add_topic(spec, definition)
    except BagError:
        return None


# --------------------------------------------------------------------------- reindex


def reindex(path: str | Path) -> Path:
    """Write ``metadata.yaml`` (rosbag2 version 9) for the MCAP files of a directory."""
    directory = Path(path)
    if not directory.is_dir():
        raise BagError(f"{directory} is not a directory")
    files = find_bag_files(directory)
    infos, topics = [], {}
    for file in files:
        info, specs, _compression, _complete, _lib, _profile = file_info(file)
        infos.append(info)
        for name, spec in specs.items():
            topics.setdefault(name, spec)
    # compression_format is rosbag2's own file/message compression (none here), not the
    # MCAP chunk compression
    metadata = rosbag2_metadata(infos, topics, "")
    out = directory / "metadata.yaml"
    out.write_text(dump_yaml({"rosbag2_bagfile_information": metadata}), encoding="utf-8")
    return out


# --------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bag_tools", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="topics, types, counts and duration of a bag")
    p_info.add_argument("bags", nargs="+", type=Path)
    p_rec = sub.add_parser("recover", help="rewrite an unfinished/truncated file whole")
    p_rec.add_argument("file", type=Path)
    p_rec.add_argument("-o", "--output", type=Path, default=None)
    p_rec.add_argument("--in-place", action="store_true",
                       help="replace FILE (the original is kept as FILE.orig)")
    p_rec.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    p_idx = sub.add_parser("reindex", help="write metadata.yaml for a directory of MCAP files")
    p_idx.add_argument("directory", type=Path)
    args = parser.parse_args(argv)
    try:
        if args.command == "info":
            for k, bag in enumerate(args.bags):
                if k:
                    print()
                print(format_info(bag_info(bag)))
        elif args.command == "recover":
            result = recover(args.file, args.output, args.compression, args.in_place)
            state = ("the source was complete" if result.source_complete
                     else f"the source ends early ({result.stop_reason})")
            print(f"recovered {result.messages} messages into {result.output}; {state}")
            for name, count in sorted(result.topics.items()):
                print(f"  {name}: {count}")
            if result.skipped:
                print(f"  skipped {result.skipped} messages of channels without a schema")
        elif args.command == "reindex":
            print(f"wrote {reindex(args.directory)}")
    except BagError as exc:
        print(f"bag_tools: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
