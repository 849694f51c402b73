"""``./kr6 bench bridge``: foxglove_bridge CPU, end-to-end latency and loss at 250 Hz.

A publisher thread sends ``/joint_states`` (6 joints) and ``/tf`` (6 transforms) at
250 Hz each, stamped with the wall time just before publishing; latency is the client's
receive time minus that stamp (same host, same clock). Phases, one bridge process:

1. baseline: a bare raw rclpy subscriber (this process) -- the DDS floor;
2. one Foxglove client for ``--duration`` s (target: no message lost, added latency p50
   <= 2 ms over the baseline, bridge <= 10 % of one core);
3. three clients;
4. three clients, one of which stops reading for 5 s: the others' message count in that
   window against what was published in it (target: within 1 %).

Bridge CPU is user + system time of its process (``/proc``) over each phase.
"""

from __future__ import annotations

import argparse
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import TransformStamped
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_bringup_scripts.bag.cdr import header_stamp_ns
from kr6_description.ros import names, qos
from kr6_system_tests.foxglove_client import FoxgloveClient, Received, bridge_url
from ros_bench import bench_session, cpu_seconds, verdict

RATE_HZ = 250.0
#: As the bridge names its channels (fully qualified).
JOINT_STATES = names.resolve(names.JOINT_STATES)
TOPICS = (JOINT_STATES, names.TF)
BASELINE_S = 10.0
THREE_S = 20.0
STALL_S = 5.0
DRAIN_S = 1.0
START_TIMEOUT_S = 30.0
TARGET_ADDED_P50_S = 2e-3
TARGET_CPU = 0.10
TARGET_RATE = 0.01


def stamp_of(topic: str, data: bytes) -> int:
    """Stamp (ns) of a CDR JointState (header first) or TFMessage (first transform's)."""
    if topic == names.TF:
        fmt = "<iI" if data[1] & 1 else ">iI"
        sec, nanosec = struct.unpack_from(fmt, data, 8)
        return sec * 1_000_000_000 + nanosec
    return header_stamp_ns(data)


class Publisher:
    """250 Hz /joint_states + /tf from a thread, paced by absolute time."""

    def __init__(self, node) -> None:
        self.pubs = {t: node.create_publisher(m, t, qos.STATE)
                     for t, m in ((JOINT_STATES, JointState), (names.TF, TFMessage))}
        self.js = JointState(name=[f"joint_a{i}" for i in range(1, 7)], position=[0.1] * 6,
                             velocity=[0.0] * 6, effort=[1.0] * 6)
        self.tf = TFMessage(transforms=[TransformStamped(child_frame_id=f"link_{i}")
                                        for i in range(1, 7)])
        for t in self.tf.transforms:
            t.header.frame_id = "base_link"
            t.transform.rotation.w = 1.0
        self.stamps: dict[str, list[int]] = {t: [] for t in TOPICS}
        self.recording = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        period = 1.0 / RATE_HZ
        next_t = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            for topic, msg in ((JOINT_STATES, self.js), (names.TF, self.tf)):
                now = time.time_ns()
                sec, nanosec = divmod(now, 1_000_000_000)
                headers = [msg.header] if topic == JOINT_STATES else \
                    [t.header for t in msg.transforms]
                for h in headers:
                    h.stamp.sec, h.stamp.nanosec = sec, nanosec
                if topic == JOINT_STATES:
                    msg.position[0] = 1e-3 * (k % 1000)
                self.pubs[topic].publish(msg)
                if self.recording:
                    self.stamps[topic].append(now)
            next_t += period              # behind after a stall: catch up, skip nothing
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)


@dataclass
class Reader:
    """A client read by its own thread; ``paused`` makes it stop reading."""

    client: FoxgloveClient
    latencies: list[float] = field(default_factory=list)
    stamps: dict[str, list[int]] = field(default_factory=lambda: {t: [] for t in TOPICS})
    paused: threading.Event = field(default_factory=threading.Event)
    stop: threading.Event = field(default_factory=threading.Event)
    record: bool = False

    def on_message(self, item: Received) -> None:
        stamp = stamp_of(item.topic, item.payload)
        if self.record:
            self.latencies.append((item.receive_ns - stamp) * 1e-9)
            self.stamps[item.topic].append(stamp)

    def run(self) -> None:
        self.client.on_message = self.on_message
        while not self.stop.is_set():
            if self.paused.is_set():
                time.sleep(0.01)
                continue
            self.client.poll(0.05)
            for topic in TOPICS:            # keep memory flat: the callback has the data
                self.client.received.get(topic, []).clear()


def percentiles(samples: list[float]) -> str:
    a = np.array(samples)
    return f"p50 {np.percentile(a, 50) * 1e3:6.3f} ms  p99 {np.percentile(a, 99) * 1e3:7.3f} ms"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="seconds of the one-client phase")
    args = parser.parse_args()
    ok = True
    with bench_session() as s:
        bridge = s.start("foxglove_bridge", ["-p", "port:=0"])
        url = bridge_url(bridge.log_path, START_TIMEOUT_S, bridge.alive)
        load = Publisher(s.node)
        load.start()

        # 1. baseline: a raw rclpy subscriber in this process
        base = {t: [] for t in TOPICS}
        for topic in TOPICS:
            s.node.create_subscription(
                JointState if topic == JOINT_STATES else TFMessage, topic,
                lambda data, t=topic: base[t].append(time.time_ns() - stamp_of(t, data)),
                qos.RECORDER, raw=True)
        deadline = time.monotonic() + BASELINE_S
        while time.monotonic() < deadline:
            s.executor.spin_once(timeout_sec=0.1)
        for sub in list(s.node.subscriptions):
            s.node.destroy_subscription(sub)
        baseline = [x * 1e-9 for t in TOPICS for x in base[t][int(RATE_HZ):]]
        base_p50 = float(np.percentile(baseline, 50))
        print(f"baseline raw rclpy subscriber      {percentiles(baseline)}  "
              f"({len(baseline)} msgs)")

        readers: list[Reader] = []
        threads: list[threading.Thread] = []

        def add_reader() -> Reader:
            client = FoxgloveClient.open(url)
            client.wait_for_channels(list(TOPICS), START_TIMEOUT_S)
            for topic in TOPICS:
                client.subscribe(topic)
            reader = Reader(client)
            readers.append(reader)
            threads.append(threading.Thread(target=reader.run, daemon=True))
            threads[-1].start()
            return reader

        def phase(seconds: float, stall: Reader | None = None) -> tuple[float, dict, tuple]:
            for r in readers:
                r.latencies.clear()
                r.stamps = {t: [] for t in TOPICS}
                r.record = True
            load.stamps = {t: [] for t in TOPICS}
            load.recording = True
            cpu0, t0 = cpu_seconds(bridge.pid), time.monotonic()
            window = (0, 0)
            if stall is None:
                time.sleep(seconds)
            else:
                time.sleep((seconds - STALL_S) / 2)
                w0 = time.time_ns()
                stall.paused.set()
                time.sleep(STALL_S)
                stall.paused.clear()
                window = (w0, time.time_ns())
                time.sleep((seconds - STALL_S) / 2)
            load.recording = False
            cpu = (cpu_seconds(bridge.pid) - cpu0) / (time.monotonic() - t0)
            time.sleep(DRAIN_S)
            for r in readers:
                r.record = False
            return cpu, {t: list(load.stamps[t]) for t in TOPICS}, window

        # 2. one client
        first = add_reader()
        time.sleep(1.0)
        cpu, sent, _w = phase(args.duration)
        lost = {t: len(set(sent[t]) - set(first.stamps[t])) for t in TOPICS}
        added = float(np.percentile(first.latencies, 50)) - base_p50
        print(f"bridge, 1 client ({args.duration:.0f} s)           "
              f"{percentiles(first.latencies)}  added p50 {added * 1e3:.3f} ms "
              f"(target <= 2 ms): {verdict(added <= TARGET_ADDED_P50_S)}")
        print(f"  lost {lost} of {[len(sent[t]) for t in TOPICS]} (target 0): "
              f"{verdict(not any(lost.values()))}")
        print(f"  bridge CPU {cpu * 100:.1f} % of a core (target <= 10 %): "
              f"{verdict(cpu <= TARGET_CPU)}")
        ok &= added <= TARGET_ADDED_P50_S and not any(lost.values()) and cpu <= TARGET_CPU

        # 3. three clients
        add_reader()
        add_reader()
        time.sleep(1.0)
        cpu, sent, _w = phase(THREE_S)
        for i, r in enumerate(readers):
            lost = sum(len(set(sent[t]) - set(r.stamps[t])) for t in TOPICS)
            print(f"bridge, 3 clients, client {i}        {percentiles(r.latencies)}  "
                  f"lost {lost}")
        print(f"  bridge CPU {cpu * 100:.1f} % of a core")

        # 4. one of three stops reading for 5 s
        slow = readers[2]
        cpu, sent, (w0, w1) = phase(THREE_S, stall=slow)
        published = sum(sum(w0 <= x <= w1 for x in sent[t]) for t in TOPICS)
        for i, r in enumerate(readers[:2]):
            got = sum(sum(w0 <= x <= w1 for x in r.stamps[t]) for t in TOPICS)
            ratio = got / max(1, published)
            print(f"stall: client {i} got {got} of {published} published in the 5 s window "
                  f"({ratio * 100:.2f} %, target >= 99 %): {verdict(ratio >= 1 - TARGET_RATE)}"
                  f"  {percentiles(r.latencies)}")
            ok &= ratio >= 1 - TARGET_RATE
        lost_slow = sum(len(set(sent[t]) - set(slow.stamps[t])) for t in TOPICS)
        print(f"stall: the slow client lost {lost_slow} (its own oldest); bridge CPU "
              f"{cpu * 100:.1f} %")
        for r in readers:
            r.stop.set()
        for t in threads:
            t.join(timeout=2.0)
        for r in readers:
            r.client.close()
        load.stop()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
