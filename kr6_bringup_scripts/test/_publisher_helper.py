"""Test helper process: publishes JointState streams and a latched /robot_description.

Run as ``python _publisher_helper.py --report FILE [--duration S] ...``. Messages are
stamped on an ideal schedule, ``stamp_k = t0 + k * period`` (system clock, ns), and
published no earlier than their stamp (absolute-time pacing: a host stall is caught up,
never accumulated). On exit (SIGINT, SIGTERM or ``--duration``) the report file gets
``{topic: {"t0_ns", "period_ns", "count"}}`` so a test knows exactly what was sent.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from kr6_description.ros import qos

JOINT_NAMES = [f"joint_a{i}" for i in range(1, 7)]
#: The stack's state-stream QoS with a history as deep as the recorder's queue.
STREAM_QOS = copy.copy(qos.STATE)
STREAM_QOS.depth = qos.RECORDER_DEPTH


class _Stream:
    """One periodic JointState topic."""

    def __init__(self, node: Node, topic: str, rate_hz: float, t0_ns: int) -> None:
        self.topic = topic
        self.period_ns = int(round(1e9 / rate_hz))
        self.t0_ns = t0_ns
        self.count = 0
        self.pub = node.create_publisher(JointState, topic, STREAM_QOS)
        self.msg = JointState(name=list(JOINT_NAMES))

    @property
    def next_ns(self) -> int:
        return self.t0_ns + self.count * self.period_ns

    def publish(self) -> None:
        stamp = self.next_ns
        t = (stamp - self.t0_ns) * 1e-9
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(stamp, 10**9)
        self.msg.position = [0.5 * math.sin(0.5 * t + i) for i in range(6)]
        self.msg.velocity = [0.25 * math.cos(0.5 * t + i) for i in range(6)]
        self.pub.publish(self.msg)
        self.count += 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", type=Path, required=True)
    parser.add_argument("--duration", type=float, default=60.0, help="s")
    parser.add_argument("--joint-states-hz", type=float, default=1000.0)
    parser.add_argument("--setpoint-hz", type=float, default=0.0)
    parser.add_argument("--description", default="<robot name='kr6_2'/>")
    args = parser.parse_args(argv)

    stop = {"flag": False}

    def _stop(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node("kr6_test_publisher")
    latched = node.create_publisher(String, "/robot_description", qos.LATCHED)
    latched.publish(String(data=args.description))
    t0_ns = time.time_ns() + 200_000_000
    streams = [_Stream(node, "/joint_states", args.joint_states_hz, t0_ns)]
    if args.setpoint_hz > 0:
        streams.append(_Stream(node, "/kr6/joint_setpoint", args.setpoint_hz, t0_ns))
    end_ns = t0_ns + int(args.duration * 1e9)
    try:
        while not stop["flag"]:
            stream = min(streams, key=lambda s: s.next_ns)
            due = stream.next_ns
            if due >= end_ns:
                break
            wait_s = (due - time.time_ns()) * 1e-9
            if wait_s > 0:
                time.sleep(min(wait_s, 0.05))
                continue
            stream.publish()
    finally:
        report = {s.topic: {"t0_ns": s.t0_ns, "period_ns": s.period_ns, "count": s.count}
                  for s in streams}
        tmp = args.report.with_suffix(".tmp")
        tmp.write_text(json.dumps(report))
        tmp.replace(args.report)
        time.sleep(0.5)  # let reliable retransmissions finish
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
