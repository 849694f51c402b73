"""``kr6_replay``: republish a ROS 2 MCAP bag with its original timing and QoS.

Usage (also ``./kr6 replay BAG ...``)::

    python -m kr6_bringup_scripts.bag.player BAG [--rate R] [--loop] [--topics T ...]
        [--start-offset S] [--clock [HZ]] [--delay S] [--wait-for-subscribers S]
        [--ros-args ...]

``BAG`` is a file, a split set's base name or a directory (see
:func:`~kr6_bringup_scripts.bag.tools.find_bag_files`); unfinished files play up to their
last intact chunk. Each topic gets one publisher with the recorded QoS (channel metadata
``offered_qos_profiles``: reliability, durability, history/depth; transient local keeps
the last message for late joiners). Latched topics go first: the last message of each
transient-local topic at or before the start time (its first one if none) is published
before the timed messages. Timing is by ``log_time``: message k is due at
``wall_start + (log_time_k - bag_start) / rate`` on the monotonic clock, so a stall is
caught up and never accumulates. ``--clock`` publishes ``rosgraph_msgs/Clock`` (bag time)
at HZ (100 by default). Messages are published as their recorded CDR bytes (raw publish).

Before the first message the player waits (bounded, ``--wait-for-subscribers`` or
``MATCH_TIMEOUT_S``) until every publisher has matched the subscribers discovery shows
on its topic, and the robot's command topics (``names.ROBOT_COMMANDS``) at least one: a
lock-step sim_robot steps once per command, so its first command must not be lost.
``--wait-for-subscribers S`` asks for a subscriber on every topic.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from kr6_bringup_scripts.bag.definitions import MessageDefinitionError, message_class
from kr6_bringup_scripts.bag.metadata import BagError, OfferedQos, TopicSpec
from kr6_bringup_scripts.bag.tools import (StreamScan, find_bag_files, iter_messages,
                                           read_summary, stream_records, topic_spec)
from kr6_description.ros import names
from kr6_description.ros.client import subscribers_matched
from kr6_description.ros.qos import CLOCK as CLOCK_QOS

#: Depth when the bag does not say (discovery reports depth 0 for remote publishers).
DEFAULT_DEPTH = 1000
LATCHED_DEFAULT_DEPTH = 1
ACK_TIMEOUT_S = 2.0
MAX_SLEEP_S = 0.05
#: Longest wait for the subscribers of the robot's command topics and for matching.
MATCH_TIMEOUT_S = 5.0


class PlayerError(RuntimeError):
    """The bag cannot be played (no messages, unknown types, bad arguments)."""


# --------------------------------------------------------------------------- pure parts


def publisher_qos(offered: Sequence[OfferedQos], latched_messages: int = 1) -> QoSProfile:
    """The recorded publishers' QoS: reliable/transient local only if all of them were;
    keep_all if they were, else keep_last with their depth (default when unknown)."""
    reliable = all(q.reliability != "best_effort" for q in offered)
    transient = bool(offered) and all(q.durability == "transient_local" for q in offered)
    depths = [q.depth for q in offered if q.history == "keep_last" and q.depth > 0]
    if offered and all(q.history == "keep_all" for q in offered):
        history, depth = HistoryPolicy.KEEP_ALL, DEFAULT_DEPTH
    else:
        history = HistoryPolicy.KEEP_LAST
        depth = max(depths) if depths else (LATCHED_DEFAULT_DEPTH if transient
                                            else DEFAULT_DEPTH)
        if transient:
            depth = max(depth, latched_messages)
    return QoSProfile(history=history, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient
                      else DurabilityPolicy.VOLATILE)


@dataclass
class BagContents:
    """Topics of a bag (all files) and its time span (ns since the epoch)."""

    files: list[Path]
    topics: dict[str, TopicSpec]
    start_ns: int
    end_ns: int


def scan_bag(files: Sequence[Path]) -> BagContents:
    """Topics, types, offered QoS and time span of every file (summary or stream scan)."""
    topics: dict[str, TopicSpec] = {}
    start, end = None, None
    for path in files:
        summary = read_summary(path)
        if summary is not None:
            for channel in summary.channels.values():
                topics.setdefault(channel.topic, topic_spec(
                    channel, summary.schemas.get(channel.schema_id)))
            stats = summary.statistics
            if stats.message_count:
                start = stats.message_start_time if start is None \
                    else min(start, stats.message_start_time)
                end = stats.message_end_time if end is None else max(end, stats.message_end_time)
            continue
        scan = StreamScan(path)
        for message in stream_records(path, scan):
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        for channel in scan.channels.values():
            topics.setdefault(channel.topic, topic_spec(channel,
                                                        scan.schemas.get(channel.schema_id)))
    if start is None or end is None:
        raise PlayerError(f"no messages in {', '.join(str(f) for f in files)}")
    return BagContents(list(files), topics, start, end)


def bag_messages(files: Sequence[Path], topics: Sequence[str] | None = None,
                 start_ns: int | None = None) -> Iterator[tuple[str, bytes, int, int]]:
    """(topic, CDR bytes, log_time, publish_time) of every file, file after file."""
    for path in files:
        for channel, _schema, message in iter_messages(path, topics, start_ns):
            yield channel.topic, bytes(message.data), message.log_time, message.publish_time


def latched_first(contents: BagContents, start_ns: int, wanted: set[str] | None = None
                  ) -> list[tuple[str, bytes, int, int]]:
    """What to publish before the timed messages: per latched (transient-local) topic,
    its last ``depth`` messages at or before ``start_ns``, or its first message if none.

    Copies of a message repeated at the start of later splits (same topic, log and
    publish time) count once. Items are (topic, CDR bytes, log_time, publish_time).
    """
    latched = [n for n, s in contents.topics.items()
               if s.latched and (wanted is None or n in wanted)]
    if not latched:
        return []
    # The last message of each publisher is not known: keep the last ``depth``.
    depth = {n: max([1] + [q.depth for q in contents.topics[n].offered_qos]) for n in latched}
    before: dict[str, deque] = {n: deque(maxlen=depth[n]) for n in latched}
    first: dict[str, tuple[str, bytes, int, int]] = {}
    seen: set[tuple[str, int, int]] = set()
    for item in bag_messages(contents.files, latched):
        key = (item[0], item[2], item[3])
        if key in seen:
            continue
        seen.add(key)
        first.setdefault(item[0], item)
        if item[2] <= start_ns:
            before[item[0]].append(item)
    out: list[tuple[str, bytes, int, int]] = []
    for name in latched:
        if before[name]:
            out += list(before[name])
        elif name in first:
            out.append(first[name])
    return out


@dataclass
class PlayStats:
    """What one pass published; lateness is wall time behind schedule (s)."""

    published: int = 0
    latched: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    max_late_s: float = 0.0
    late_over_10ms: int = 0
    wall_s: float = 0.0


# --------------------------------------------------------------------------- node


class Player(Node):
    """The ``kr6_replay`` node: one publisher per recorded topic, then :meth:`play`."""

    def __init__(self, files: Sequence[Path], *, rate: float = 1.0, loop: bool = False,
                 topics: Sequence[str] | None = None, start_offset_s: float = 0.0,
                 clock_hz: float = 0.0, delay_s: float = 0.5,
                 wait_for_subscribers_s: float = 0.0) -> None:
        super().__init__("kr6_replay")
        if rate <= 0:
            raise PlayerError(f"--rate must be positive, not {rate}")
        if start_offset_s < 0:
            raise PlayerError(f"--start-offset must be >= 0, not {start_offset_s}")
        self.rate, self.loop, self.clock_hz = rate, loop, clock_hz
        self.delay_s, self.wait_for_subscribers_s = delay_s, wait_for_subscribers_s
        self.contents = scan_bag(files)
        wanted = None if not topics else {t if t.startswith("/") else "/" + t for t in topics}
        self.start_ns = self.contents.start_ns + int(start_offset_s * 1e9)
        self._latched = latched_first(self.contents, self.start_ns, wanted)
        self._pubs: dict[str, Any] = {}
        for name, spec in self.contents.topics.items():
            if wanted is not None and name not in wanted:
                continue
            if clock_hz > 0 and name == names.CLOCK:
                continue               # replaced by the player's own /clock
            try:
                msg_type = message_class(spec.type)
            except MessageDefinitionError as exc:
                self.get_logger().warning(f"not replaying {name}: {exc}")
                continue
            qos = publisher_qos(spec.offered_qos,
                                sum(1 for m in self._latched if m[0] == name))
            self._pubs[name] = self.create_publisher(msg_type, name, qos)
        if not self._pubs:
            raise PlayerError("none of the bag's topics can be replayed")
        self._topics = sorted(self._pubs)
        self._latched = [m for m in self._latched if m[0] in self._pubs]
        self._clock_pub = None
        if clock_hz > 0:
            from rosgraph_msgs.msg import Clock
            self._clock_type = Clock
            self._clock_pub = self.create_publisher(Clock, names.CLOCK, CLOCK_QOS)

    # ----------------------------------------------------------------- playing

    def _ok(self) -> bool:
        return self.context.ok()

    def _publish_clock(self, bag_time_ns: int) -> None:
        msg = self._clock_type()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_time_ns), 10**9)
        self._clock_pub.publish(msg)

    def wait_for_subscribers(self) -> bool:
        """Wait (bounded) until every publisher has matched the subscribers discovery
        shows (the robot's command topics at least one; every topic with
        ``wait_for_subscribers_s``)."""
        every = self.wait_for_subscribers_s > 0
        deadline = time.monotonic() + (self.wait_for_subscribers_s if every
                                       else MATCH_TIMEOUT_S)
        while self._ok():
            missing = [n for n, p in self._pubs.items() if not subscribers_matched(
                self, p, 1 if every or names.split(n, names.ROBOT_COMMANDS) else 0)]
            if not missing:
                return True
            if time.monotonic() >= deadline:
                self.get_logger().warning(f"subscribers not matched on {', '.join(missing)}")
                return False
            time.sleep(0.01)
        return False

    def play(self) -> list[PlayStats]:
        """Publish the bag (every pass if ``loop``); returns the statistics of each pass."""
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        self.wait_for_subscribers()
        passes = []
        latched_keys = {(m[0], m[2], m[3]) for m in self._latched}
        first_pass = True
        while self._ok():
            stats = PlayStats()
            if first_pass:
                for topic, data, _log, _pub in self._latched:
                    self._pubs[topic].publish(data)
                    stats.latched += 1
            stats = self._play_pass(stats, latched_keys)
            passes.append(stats)
            first_pass = False
            if not self.loop:
                break
        self._wait_acked()
        return passes

    def _play_pass(self, stats: PlayStats, skip: set[tuple[str, int, int]]) -> PlayStats:
        rate, start = self.rate, self.start_ns
        clock_period_ns = int(1e9 / self.clock_hz) if self._clock_pub is not None else 0
        messages = bag_messages(self.contents.files, self._topics, start)
        head = next(messages, None)          # opens and indexes the file before timing
        wall0 = time.monotonic_ns()
        next_clock = wall0
        if clock_period_ns:
            self._publish_clock(start)
            next_clock += clock_period_ns
        seen_latched: set[tuple[str, int, int]] = set()
        latched_topics = {n for n, s in self.contents.topics.items() if s.latched}
        publishers = self._pubs
        for topic, data, log_time, publish_time in itertools.chain(
                [head] if head is not None else [], messages):
            if topic in latched_topics:
                key = (topic, log_time, publish_time)
                if key in skip or key in seen_latched:
                    continue
                seen_latched.add(key)
            due = wall0 + int((log_time - start) / rate)
            while True:
                now = time.monotonic_ns()
                if clock_period_ns and now >= next_clock:
                    self._publish_clock(start + int((now - wall0) * rate))
                    next_clock += clock_period_ns * ((now - next_clock) // clock_period_ns + 1)
                    continue
                wait_ns = due - now
                if clock_period_ns:
                    wait_ns = min(wait_ns, next_clock - now)
                if wait_ns <= 0:
                    break
                time.sleep(min(wait_ns * 1e-9, MAX_SLEEP_S))
                if not self._ok():
                    return stats
            if not self._ok():
                return stats
            late_s = (time.monotonic_ns() - due) * 1e-9
            if late_s > stats.max_late_s:
                stats.max_late_s = late_s
            if late_s > 0.01:
                stats.late_over_10ms += 1
            try:
                publishers[topic].publish(data)
            except Exception:         # noqa: BLE001 -- only expected while shutting down
                if not self._ok():
                    return stats
                raise
            stats.published += 1
            stats.per_topic[topic] = stats.per_topic.get(topic, 0) + 1
        stats.wall_s = (time.monotonic_ns() - wall0) * 1e-9
        return stats

    def _wait_acked(self) -> None:
        """Let reliable publishers deliver their last messages (bounded in total)."""
        deadline = time.monotonic() + ACK_TIMEOUT_S
        for publisher in self._pubs.values():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self._ok():
                break
            try:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))
            except Exception:     # noqa: BLE001 -- shutting down: nothing left to wait for
                break


# --------------------------------------------------------------------------- CLI


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="kr6_replay", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="bag file, split set base name or directory")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (> 0)")
    parser.add_argument("--loop", action="store_true", help="play again and again")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="start this many seconds into the bag")
    parser.add_argument("--clock", type=float, nargs="?", const=100.0, default=0.0,
                        metavar="HZ", help="publish /clock (bag time) at HZ (100)")
    parser.add_argument("--delay", type=float, default=0.5, metavar="S",
                        help="wait after creating the publishers (discovery)")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber on every topic (default: "
                             f"up to {MATCH_TIMEOUT_S:g} s for the robot's command topics "
                             "only)")
    return parser.parse_args(list(argv))


def main(args: list[str] | None = None) -> int:
    argv = remove_ros_args(args=sys.argv if args is None else ["kr6_replay", *args])[1:]
    opts = parse_args(argv)
    try:
        files = find_bag_files(opts.bag)
    except BagError as exc:
        print(f"kr6_replay: error: {exc}", file=sys.stderr)
        return 1
    rclpy.init(args=None if args is None else ["kr6_replay", *args])
    node = None
    rc = 0
    try:
        node = Player(files, rate=opts.rate, loop=opts.loop, topics=opts.topics,
                      start_offset_s=opts.start_offset, clock_hz=opts.clock,
                      delay_s=opts.delay, wait_for_subscribers_s=opts.wait_for_subscribers)
        for k, stats in enumerate(node.play()):
            print(f"kr6_replay: pass {k + 1}: {stats.published} messages"
                  f" (+{stats.latched} latched first) in {stats.wall_s:.2f} s;"
                  f" max {stats.max_late_s * 1e3:.1f} ms behind schedule,"
                  f" {stats.late_over_10ms} messages > 10 ms late", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PlayerError, BagError) as exc:
        print(f"kr6_replay: error: {exc}", file=sys.stderr)
        rc = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
