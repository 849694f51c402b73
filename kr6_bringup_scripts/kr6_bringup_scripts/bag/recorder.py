"""``kr6_record``: record ROS 2 topics into MCAP bags, rosbag2-compatible.

Usage (also ``./kr6 record FILE ...``)::

    python -m kr6_bringup_scripts.bag.recorder FILE [--topics T ...] [--regex R]
        [--split-size MB] [--split-duration S] [--compression zstd|lz4|none]
        [--include-hidden] [--best-effort] [--namespace NS ...] [--ros-args ...]

Records every topic (or the listed / matching ones) as it comes off the wire -- ``/tf``
and ``/tf_static`` too (robot_state_publisher's); it computes nothing. The contract's
topics (``names.TOPIC_TYPES``, of the root namespace's stack or of each ``--namespace``
robot's) are subscribed from the start, before their publishers
exist, and the recorder reports ready ("recording to FILE") once its subscriptions have
matched the publishers discovery already knows (bounded by ``MATCH_TIMEOUT_S``): a
message of a kr6 topic published after that is in the bag, provided its publisher
waited for its subscribers to match (``ros/client.py`` ``wait_for_subscribers``). Other
topics are subscribed as soon as discovery shows them (polled every
``DISCOVERY_PERIOD_S``). Each topic is subscribed with ``raw=True`` (CDR bytes, no
deserialisation), depth ``qos.RECORDER_DEPTH``, reliability and durability adapted to
its publishers (transient local if all publishers are: ``/robot_description``,
``/tf_static``). Subscriptions are not run by the executor: a drain thread takes every
waiting message each 50 ms straight into the
:class:`~kr6_bringup_scripts.bag.writer.BagWriter` (a quarter of the CPU of one executor
callback per message); the executor only polls the graph and serves parameters.
``log_time`` is the DDS receive time, ``publish_time`` the DDS source time; under
``use_sim_time`` both are mapped to simulated time (:class:`SimTimeMap`, as rosbag2
stamps with its node clock), so that a bag of a faster-than-real-time run replays at
simulated speed. Discovery runs on the wall clock either way.

On SIGINT/SIGTERM (rclpy shuts the context down, ``spin`` returns) the last waiting
messages are taken and the bag is closed with summary and index; a line per topic is
printed (messages, drops) and ``FILE.summary.json`` written next to the bag.
"""

from __future__ import annotations

import argparse
import copy
import json
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args

from kr6_bringup_scripts.bag.cdr import header_stamp_ns
from kr6_bringup_scripts.bag.definitions import (MessageDefinitionError, MessageDefinitions,
                                                 canonical_type_name, message_class)
from kr6_bringup_scripts.bag.metadata import (DURATION_INFINITE_NS, BagError, OfferedQos,
                                              TopicSpec, summary_path)
from kr6_bringup_scripts.bag.writer import BagWriter, GapDetector
from kr6_description.ros import names
from kr6_description.ros.node_main import steady_clock
from kr6_description.ros.qos import RECORDER, TOPIC_QOS
from kr6_description.ros.service_thread import NotForTheExecutor

DRAIN_PERIOD_S = 0.05
DISCOVERY_PERIOD_S = 0.1
DRAIN_JOIN_TIMEOUT_S = 5.0
#: Longest wait at start for the subscriptions to match the publishers already there.
MATCH_TIMEOUT_S = 2.0
#: ... and how long discovery must have shown nothing new before the recorder is ready.
GRAPH_STABLE_S = 0.3
#: Bound of one drain of one subscription (more than a second of 1 kHz data).
MAX_TAKE_PER_DRAIN = 5000


class RecorderError(RuntimeError):
    """The recorder cannot start (bad arguments, unwritable bag)."""


# --------------------------------------------------------------------------- pure parts


@dataclass(frozen=True)
class TopicSelection:
    """Which topics to record: the listed ones and those matching ``regex`` (re.search);
    everything (hidden topics only with ``include_hidden``) if neither is given."""

    topics: tuple[str, ...] = ()
    regex: str | None = None
    include_hidden: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "topics",
                           tuple(t if t.startswith("/") else "/" + t for t in self.topics))
        if self.regex is not None:
            try:
                re.compile(self.regex)
            except re.error as exc:
                raise RecorderError(f"--regex '{self.regex}': {exc}") from None

    def matches(self, topic: str) -> bool:
        if self.topics or self.regex:
            return topic in self.topics or bool(self.regex and re.search(self.regex, topic))
        return self.include_hidden or not any(p.startswith("_") for p in topic.split("/"))


@dataclass
class SimTimeMap:
    """DDS receive times (wall ns) -> simulated time (ns), for log times under
    ``use_sim_time``.

    Every drain observes (wall now, ROS now); a message taken then was received since
    the previous drain and gets the simulated time extrapolated back from this
    observation at the rate of simulated over wall time since the previous one (the
    newest ROS time until there are two).
    """

    wall_ns: int = 0
    sim_ns: int = 0
    rate: float = 0.0

    def observe(self, wall_ns: int, sim_ns: int) -> None:
        if self.wall_ns and wall_ns > self.wall_ns:
            self.rate = max(0.0, (sim_ns - self.sim_ns) / (wall_ns - self.wall_ns))
        self.wall_ns, self.sim_ns = wall_ns, sim_ns

    def to_sim(self, wall_ns: int) -> int:
        return max(0, self.sim_ns - int((self.wall_ns - wall_ns) * self.rate))


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """rclpy QoSProfile (as discovered for a publisher) -> the rosbag2 description."""
    def policy(value: Any, enum: Any) -> str:
        try:
            return enum(value).name.lower()
        except ValueError:
            return "unknown"

    def ns(duration: Any) -> int:
        value = int(duration.nanoseconds)
        return DURATION_INFINITE_NS if value >= DURATION_INFINITE_NS else value

    return OfferedQos(history=policy(profile.history, HistoryPolicy),
                      depth=int(profile.depth),
                      reliability=policy(profile.reliability, ReliabilityPolicy),
                      durability=policy(profile.durability, DurabilityPolicy),
                      deadline_ns=ns(profile.deadline), lifespan_ns=ns(profile.lifespan),
                      liveliness=policy(profile.liveliness, LivelinessPolicy),
                      liveliness_lease_duration_ns=ns(profile.liveliness_lease_duration),
                      avoid_ros_namespace_conventions=bool(
                          profile.avoid_ros_namespace_conventions))


def subscription_qos(publisher_profiles: Sequence[QoSProfile],
                     best_effort: bool = False) -> QoSProfile:
    """``qos.RECORDER`` adapted to the publishers (as rosbag2's adapt_request_to_offers):
    reliable only if all of them are, transient local only if all of them are.

    ``best_effort``: volatile topics are taken best effort even from reliable publishers
    (latched ones stay reliable): no acknowledgements, so the publishers pay nothing for
    the recorder; a lost sample still shows as a drop (sequence gap) in the summary.
    """
    qos = copy.copy(RECORDER)
    if publisher_profiles and not all(p.reliability == ReliabilityPolicy.RELIABLE
                                      for p in publisher_profiles):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if publisher_profiles and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for p in publisher_profiles):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    elif best_effort:
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def _topic_spec(name: str, type_name: str, publishers: Sequence[Any]) -> TopicSpec:
    """The bag's description of a topic from its discovered publishers."""
    hashes = {str(p.topic_type_hash) for p in publishers}
    return TopicSpec(name, type_name, tuple(offered_qos(p.qos_profile) for p in publishers),
                     hashes.pop() if len(hashes) == 1 else "")


def _suits(subscription: QoSProfile, publisher_profiles: Sequence[QoSProfile]) -> bool:
    """True if every publisher can serve ``subscription`` (DDS request/offer rules for
    reliability and durability)."""
    return all((subscription.reliability != ReliabilityPolicy.RELIABLE or
                p.reliability == ReliabilityPolicy.RELIABLE) and
               (subscription.durability != DurabilityPolicy.TRANSIENT_LOCAL or
                p.durability == DurabilityPolicy.TRANSIENT_LOCAL)
               for p in publisher_profiles)


@dataclass
class _Recorded:
    """One recorded topic; ``topic_id`` is None until it is registered in the bag (when
    its publishers are discovered, or at its first message)."""

    name: str
    type: str
    topic_id: int | None
    subscription: Subscription
    has_header: bool
    latched: bool
    spec: TopicSpec
    gaps: GapDetector = field(default_factory=GapDetector)
    single_publisher: bool = True
    take_errors: int = 0
    publisher_count: int = -1
    matched: int = 0


# --------------------------------------------------------------------------- node


class Recorder(Node):
    """The ``kr6_record`` node: subscriptions polled into a :class:`BagWriter`.

    The contract's topics (``names.TOPIC_TYPES``, published with ``qos.TOPIC_QOS``) of the
    stacks in ``namespaces`` are subscribed at once, before any publisher is known, so
    that nothing of them published after the recorder is ready is lost; other topics
    (other robots' too) as soon as discovery shows them
    (every ``DISCOVERY_PERIOD_S``). A subscription that does not suit the publishers
    that appear (a best-effort or volatile publisher of a topic the contract says is
    reliable or latched) is replaced by one adapted to them.
    """

    def __init__(self, writer: BagWriter, selection: TopicSelection = TopicSelection(),
                 best_effort: bool = False, namespaces: Sequence[str] = ("/",)) -> None:
        super().__init__("kr6_record")
        self.writer = writer
        self.selection = selection
        self._definitions = MessageDefinitions()
        self._polled = NotForTheExecutor()
        self._recorded: list[_Recorded] = []
        self._ignored: set[str] = set()
        self._best_effort = best_effort
        self._errors = 0
        self._sim_time = (SimTimeMap() if self.get_parameter("use_sim_time").value
                          else None)
        self.closed = False
        # The drain thread and discovery (executor thread) share subscriptions and writer.
        self._lock = threading.Lock()
        self._stop = threading.Event()
        for name, type_name in names.contract_topics(namespaces).items():
            if selection.matches(name):
                self._subscribe(name, type_name, [TOPIC_QOS[names.split(name)[1]]])
        self._discover()
        self._wait_matched(MATCH_TIMEOUT_S)
        self.create_timer(DISCOVERY_PERIOD_S, self._on_discover, clock=steady_clock())
        self._drainer = threading.Thread(target=self._drain_loop, name="bag-drain",
                                         daemon=True)
        self._drainer.start()
        self.get_logger().info(f"recording to {writer.base}")

    # ----------------------------------------------------------------- graph

    def _wait_matched(self, timeout_s: float) -> bool:
        """Wait (bounded) until every subscription has matched the publishers discovery
        shows and discovery has shown nothing new for ``GRAPH_STABLE_S`` (DDS discovers
        and matches in its own threads: no spinning needed)."""
        deadline = time.monotonic() + timeout_s
        last, stable_since = None, time.monotonic()
        while time.monotonic() < deadline:
            graph = [self.count_publishers(r.name) for r in self._recorded]
            matched = [r.subscription.get_publisher_count() for r in self._recorded]
            if graph != last:
                last, stable_since = graph, time.monotonic()
            elif all(m >= g for m, g in zip(matched, graph)) and \
                    time.monotonic() - stable_since >= GRAPH_STABLE_S:
                return True
            time.sleep(0.02)
        return False

    def _on_discover(self) -> None:
        try:
            with self._lock:
                self._discover()
        except Exception as exc:      # noqa: BLE001 -- never let a callback raise
            self._report_error(f"topic discovery failed: {exc!r}")

    def _discover(self) -> None:
        recorded = {r.name for r in self._recorded}
        for name, types in self.get_topic_names_and_types():
            if name in recorded or name in self._ignored or not self.selection.matches(name):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"not recording {name}: several types {types}")
                self._ignored.add(name)
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if publishers:
                self._subscribe(name, canonical_type_name(types[0]),
                                [p.qos_profile for p in publishers], publishers)
        for rec in list(self._recorded):
            matched = rec.subscription.get_publisher_count()
            if matched != rec.matched:
                rec.matched = matched
                self.get_logger().info(f"{rec.name}: {matched} publisher(s) matched")
            count = self.count_publishers(rec.name)
            if count == rec.publisher_count:
                continue
            rec.publisher_count = count
            publishers = [p for p in self.get_publishers_info_by_topic(rec.name)
                          if canonical_type_name(p.topic_type) == rec.type]
            rec.single_publisher = len(publishers) <= 1
            if not publishers:
                continue
            if rec.topic_id is None:
                rec.spec = _topic_spec(rec.name, rec.type, publishers)
                self._register(rec)
            profiles = [p.qos_profile for p in publishers]
            if not _suits(rec.subscription.qos_profile, profiles):
                self._resubscribe(rec, profiles)
            if rec.latched and rec.topic_id is not None:
                self.writer.set_latched_depth(rec.topic_id, len(publishers))

    def _subscribe(self, name: str, type_name: str, profiles: Sequence[QoSProfile],
                   publishers: Sequence[Any] = ()) -> None:
        """Subscribe to ``name`` as ``profiles`` suggest; registered in the bag at once if
        the publishers are known, else at discovery or at the first message."""
        try:
            msg_type = message_class(type_name)
        except MessageDefinitionError as exc:
            self.get_logger().warning(f"not recording {name}: {exc}")
            self._ignored.add(name)
            return
        try:
            has_header = self._definitions.first_field_is_header(type_name)
        except MessageDefinitionError:
            has_header = False
        qos = subscription_qos(profiles, self._best_effort)
        spec = _topic_spec(name, type_name, publishers) if publishers else \
            TopicSpec(name, type_name, tuple(offered_qos(p) for p in profiles))
        rec = _Recorded(name, type_name, None, self._create(msg_type, name, qos), has_header,
                        qos.durability == DurabilityPolicy.TRANSIENT_LOCAL, spec,
                        single_publisher=len(publishers) <= 1)
        if publishers and not self._register(rec):
            self.destroy_subscription(rec.subscription)
            return
        self._recorded.append(rec)
        self.get_logger().info(f"recording {name} [{type_name}]"
                               f"{' (latched)' if rec.latched else ''}")

    def _create(self, msg_type: Any, name: str, qos: QoSProfile) -> Subscription:
        return self.create_subscription(msg_type, name, _never_called, qos, raw=True,
                                        callback_group=self._polled)

    def _register(self, rec: _Recorded) -> bool:
        """Add the topic to the bag; False (and ignored from then on) if the bag refuses."""
        try:
            rec.topic_id = self.writer.add_topic(rec.spec)
        except BagError as exc:
            self.get_logger().warning(f"not recording {rec.name}: {exc}")
            self._ignored.add(rec.name)
            return False
        return True

    def _resubscribe(self, rec: _Recorded, profiles: Sequence[QoSProfile]) -> None:
        """Replace a subscription the publishers cannot serve (taking what it holds)."""
        qos = subscription_qos(profiles, self._best_effort)
        self.get_logger().warning(
            f"{rec.name}: publishers offer {offered_qos(profiles[0]).reliability}/"
            f"{offered_qos(profiles[0]).durability}, not what the subscription asked for: "
            f"subscribing again as {qos.reliability.name.lower()}/"
            f"{qos.durability.name.lower()}")
        self._drain_one(rec)
        old = rec.subscription
        rec.subscription = self._create(old.msg_type, rec.name, qos)
        rec.latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.destroy_subscription(old)

    # ----------------------------------------------------------------- data

    def _drain_loop(self) -> None:
        """Every ``DRAIN_PERIOD_S``: take what waits into the writer (own thread, no executor
        round per wake-up: a third of the recorder's CPU at 1 kHz)."""
        while not self._stop.wait(DRAIN_PERIOD_S):
            with self._lock:
                if self.closed:
                    return
                try:
                    self.drain()
                    self.writer.tick()
                except Exception as exc:  # noqa: BLE001 -- keep recording what we can
                    self._report_error(f"writing the bag failed: {exc!r}")

    def drain(self) -> int:
        """Take every waiting message of every subscription into the writer."""
        taken = 0
        if self._sim_time is not None:
            self._sim_time.observe(time.time_ns(), self.get_clock().now().nanoseconds)
        for rec in self._recorded:
            if rec.name not in self._ignored:
                taken += self._drain_one(rec)
        return taken

    def _drain_one(self, rec: _Recorded) -> int:
        writer, gaps = self.writer, rec.gaps
        handle = rec.subscription.handle
        msg_type = rec.subscription.msg_type
        has_header = rec.has_header
        count = 0
        with handle:
            while count < MAX_TAKE_PER_DRAIN:
                try:
                    taken = handle.take_message(msg_type, True)
                except Exception as exc:  # noqa: BLE001 -- a bad sample must not stop us
                    rec.take_errors += 1
                    self._report_error(f"taking a message on {rec.name} failed: {exc!r}")
                    break
                if taken is None:
                    break
                if rec.topic_id is None and not self._register(rec):
                    break
                data, info = taken
                count += 1
                log_time = info.get("received_timestamp") or time.time_ns()
                publish_time = info.get("source_timestamp") or log_time
                if self._sim_time is not None:
                    log_time = self._sim_time.to_sim(log_time)
                    publish_time = self._sim_time.to_sim(publish_time)
                sequence = info.get("publication_sequence_number") or 0
                writer.write(rec.topic_id, data, log_time, publish_time, sequence)
                stamp = header_stamp_ns(data) if has_header else None
                gaps.observe(sequence, stamp, rec.single_publisher)
        return count

    def _report_error(self, text: str) -> None:
        self._errors += 1
        if self._errors <= 20 or self._errors % 1000 == 0:
            self.get_logger().error(text)

    # ----------------------------------------------------------------- shutdown

    def summary(self) -> dict[str, Any]:
        """Counts per topic and drops (what ``FILE.summary.json`` holds)."""
        recorded = {r.name: r for r in self._recorded}
        topics = {}
        for name, stats in self.writer.stats.items():
            rec = recorded.get(name)
            topics[name] = {"type": stats.type, "count": stats.count, "bytes": stats.bytes,
                            "drops": rec.gaps.lost if rec else 0,
                            "stamp_gaps": rec.gaps.stamp_gaps if rec else 0,
                            "late": stats.late, "take_errors": rec.take_errors if rec else 0}
        starts = [s.first_log_time for s in self.writer.stats.values() if s.count]
        ends = [s.last_log_time for s in self.writer.stats.values() if s.count]
        return {"bag": str(self.writer.base), "files": [str(p) for p in self.writer.paths],
                "start_ns": min(starts, default=0), "end_ns": max(ends, default=0),
                "duration_s": (max(ends, default=0) - min(starts, default=0)) * 1e-9,
                "message_count": sum(t["count"] for t in topics.values()),
                "drops": sum(t["drops"] or 0 for t in topics.values()),
                "drops_uncounted": sorted(n for n, t in topics.items() if t["drops"] is None),
                "stamp_gaps": sum(t["stamp_gaps"] for t in topics.values()),
                "errors": self._errors, "topics": topics}

    def close(self) -> dict[str, Any] | None:
        """Take the last messages, close the bag, print and save the summary; idempotent."""
        if self.closed:
            return None
        self._stop.set()
        self._drainer.join(timeout=DRAIN_JOIN_TIMEOUT_S)
        with self._lock:
            self.closed = True
            try:
                self.drain()
            except Exception as exc:  # noqa: BLE001 -- still close what we have
                self._report_error(f"final drain failed: {exc!r}")
            self.writer.close()
        summary = self.summary()
        path = summary_path(self.writer.base)
        try:
            path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"kr6_record: cannot write {path}: {exc}", file=sys.stderr)
        print(format_summary(summary), flush=True)
        return summary

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _never_called(msg: Any) -> None:
    """Callback of the polled subscriptions (the executor never runs them)."""


def format_summary(summary: dict[str, Any]) -> str:
    """A line per topic: count, drops, stamp gaps."""
    lines = [f"kr6_record: {summary['message_count']} messages in {summary['duration_s']:.1f} s"
             f" -> {', '.join(summary['files'])}; dropped {summary['drops']}"]
    width = max((len(n) for n in summary["topics"]), default=0)
    for name, t in sorted(summary["topics"].items()):
        drops = "n/a (several writers)" if t["drops"] is None else t["drops"]
        lines.append(f"  {name:<{width}}  {t['count']:>8} msgs  drops {drops}  "
                     f"stamp gaps {t['stamp_gaps']}  [{t['type']}]")
    return "\n".join(lines)


# --------------------------------------------------------------------------- CLI


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="kr6_record", description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path, help="bag file (.mcap appended if missing)")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="record these topics (default: all)")
    parser.add_argument("--regex", default=None, help="record topics matching (re.search)")
    parser.add_argument("--include-hidden", action="store_true",
                        help="with neither --topics nor --regex: hidden topics too")
    parser.add_argument("--split-size", type=float, default=None, metavar="MB",
                        help="start a new file at this size (MB = 10^6 bytes)")
    parser.add_argument("--split-duration", type=float, default=None, metavar="S",
                        help="start a new file after this many seconds")
    parser.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    parser.add_argument("--best-effort", action="store_true",
                        help="take volatile topics best effort even from reliable publishers "
                             "(publishers then pay no acknowledgements; drops are reported)")
    parser.add_argument("--namespace", action="append", default=[], metavar="NS",
                        help="a robot's namespace whose contract topics are subscribed from "
                             "the start (repeatable; default: the root namespace's; every "
                             "other topic is recorded once discovered anyway)")
    opts = parser.parse_args(list(argv))
    try:
        opts.namespace = [names.normalize_namespace(ns) for ns in opts.namespace] or ["/"]
    except ValueError as exc:
        parser.error(str(exc))
    return opts


def main(args: list[str] | None = None) -> int:
    argv = remove_ros_args(args=sys.argv if args is None else ["kr6_record", *args])[1:]
    opts = parse_args(argv)
    try:
        selection = TopicSelection(tuple(opts.topics), opts.regex, opts.include_hidden)
        writer = BagWriter(opts.file, compression=opts.compression,
                           split_size_bytes=None if opts.split_size is None
                           else int(opts.split_size * 1e6),
                           split_duration_s=opts.split_duration)
    except (BagError, RecorderError) as exc:
        print(f"kr6_record: error: {exc}", file=sys.stderr)
        return 1
    rclpy.init(args=None if args is None else ["kr6_record", *args])
    node = None
    try:
        node = Recorder(writer, selection, best_effort=opts.best_effort,
                        namespaces=opts.namespace)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Closing takes well under a second: a second Ctrl-C must not cut the summary off.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.destroy_node()
        else:
            writer.close()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
