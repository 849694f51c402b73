"""System tests of foxglove_bridge: a Foxglove protocol client against real node processes.

Each test starts the bridge on a free port (``port:=0``, the URL read from its log) and
the nodes it needs on a private domain; the client speaks ``foxglove.sdk.v1`` as the
Foxglove app does (:mod:`kr6_system_tests.foxglove_client`) and every message it gets
is decoded with rclpy and checked against what an in-test ROS node receives.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Callable

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from kr6_bringup_scripts.bag.cdr import serialize
from kr6_bringup_scripts.bag.definitions import MessageDefinitions
from kr6_bringup_scripts.processes import NODE_MODULES
from kr6_description.poses import rotation_angle
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import matrix_from_pose, pose_from_matrix
from kr6_interfaces.srv import GetPositionFK
from kr6_kinematics.kinematics import Kinematics
from kr6_system_tests.foxglove_client import FoxgloveClient, bridge_url
from kr6_system_tests.harness import RosTestSession

#: The node publishing /robot_description (and /tf once robot_state_publisher exists).
DESCRIPTION_NODE = "robot_state_publisher" if "robot_state_publisher" in NODE_MODULES \
    else "robot_state_publisher"
#: The names as the bridge shows them (fully qualified, root namespace).
JOINT_STATES, ROBOT_DESCRIPTION, TF, GOAL_POSE, COMPUTE_FK = (names.resolve(n) for n in (
    names.JOINT_STATES, names.ROBOT_DESCRIPTION, names.TF, names.GOAL_POSE, names.COMPUTE_FK))
START_TIMEOUT_S = 30.0
RECEIVE_TIMEOUT_S = 20.0
SETTLE_TIMEOUT_S = 15.0
GOAL_RESEND_S = 0.5
JOINT_STATE_PERIOD_NS = 4_000_000
#: sim_robot stamps are its start time plus simulated time: 4 ms within rounding.
STAMP_TOL_NS = 1_000


def contiguous(stamps) -> bool:
    """True if no period is missing (every step 4 ms within rounding)."""
    return bool(np.all(np.abs(np.diff(stamps) - JOINT_STATE_PERIOD_NS) <= STAMP_TOL_NS))
MIN_MESSAGES = 200
SETTLE_POSITION_TOL_M = 0.5e-3
SETTLE_ROTATION_TOL_RAD = 1e-3
#: The slow-client tests: a client reads nothing for SLOW_S while /bulk (BULK_BYTES every
#: BULK_PERIOD_S: 8 MB in SLOW_S, beyond a queue of SMALL_QUEUE messages plus the socket
#: buffers) goes to it; another client's rate within RATE_TOL of the publisher's.
SLOW_S = 5.0
WARMUP_S = 1.0
POLL_S = 0.05
RATE_TOL = 0.01
BULK_TOPIC = "/bulk"
BULK_BYTES = 16 * 1024
BULK_PERIOD_S = 0.01
SMALL_QUEUE = 100
PUBLISHER_TIMEOUT_S = 60.0
QUIET_S = 1.0
DRAIN_TIMEOUT_S = 30.0
JOIN_TIMEOUT_S = 10.0
STATUS_TIMEOUT_S = 10.0


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture
def bridge(ros):
    """``start(*params) -> url``; every client opened with ``open(url)`` is closed after."""
    clients: list[FoxgloveClient] = []

    class Bridge:
        proc = None

        def start(self, *params: str) -> str:
            self.proc = ros.start("foxglove_bridge",
                                  [x for p in ("port:=0", *params) for x in ("-p", p)])
            return bridge_url(self.proc.log_path, START_TIMEOUT_S, self.proc.alive)

        def open(self, url: str, **kw) -> FoxgloveClient:
            clients.append(FoxgloveClient.open(url, **kw))
            return clients[-1]

    b = Bridge()
    yield b
    for client in clients:
        client.close()
    if b.proc is not None:
        assert b.proc.alive(), b.proc.tail(40)


def decoded_states(client: FoxgloveClient) -> list[JointState]:
    return [deserialize_message(r.payload, JointState)
            for r in client.received.get(JOINT_STATES, [])]


def test_joint_states_and_latched_description_reach_clients_as_on_ros(ros, bridge):
    url = bridge.start()
    ros.start(DESCRIPTION_NODE)
    ros.start("sim_robot")
    ros_states: dict[int, list[float]] = {}
    ros_urdf: list[String] = []
    ros.node.create_subscription(JointState, JOINT_STATES, lambda m: ros_states.__setitem__(
        stamp_ns(m.header.stamp), list(m.position)), qos.RECORDER)   # deep: spun later
    ros.node.create_subscription(String, ROBOT_DESCRIPTION, ros_urdf.append, qos.LATCHED)
    client = bridge.open(url)
    assert client.server_info["supportedEncodings"] == ["cdr", "json"]
    client.wait_for_channels([JOINT_STATES, ROBOT_DESCRIPTION], START_TIMEOUT_S)
    definitions = MessageDefinitions()
    for topic, type_name in ((JOINT_STATES, "sensor_msgs/msg/JointState"),
                             (ROBOT_DESCRIPTION, "std_msgs/msg/String")):
        channel = client.channels[topic]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == \
            ("cdr", "ros2msg", type_name)
        assert channel["schema"] == definitions.get(type_name).text
    ros.spin_until(lambda: len(ros_states) > 0, START_TIMEOUT_S)
    client.subscribe(JOINT_STATES)
    client.subscribe(ROBOT_DESCRIPTION)
    assert client.poll_until(lambda: len(client.received.get(JOINT_STATES, []))
                             >= MIN_MESSAGES and ROBOT_DESCRIPTION in client.received,
                             RECEIVE_TIMEOUT_S), client.received.keys()
    states = decoded_states(client)
    last = stamp_ns(states[-1].header.stamp)
    assert ros.spin_until(lambda: ros_urdf and max(ros_states) >= last, RECEIVE_TIMEOUT_S)
    stamps = [stamp_ns(s.header.stamp) for s in states]
    assert contiguous(stamps), [(i, d) for i, d in enumerate(np.diff(stamps)) if abs(d - JOINT_STATE_PERIOD_NS) > STAMP_TOL_NS]
    compared = [s for s in states if stamp_ns(s.header.stamp) >= min(ros_states)]
    assert len(compared) >= MIN_MESSAGES // 2
    for state in compared:
        assert list(state.position) == ros_states[stamp_ns(state.header.stamp)]
        assert list(state.name) == [f"joint_a{i}" for i in range(1, 7)]
    urdfs = [deserialize_message(r.payload, String).data
             for r in client.received[ROBOT_DESCRIPTION]]
    assert urdfs and set(urdfs) == {ros_urdf[0].data} and "<robot" in urdfs[0], \
        "the latched description (maybe repeated for a later subscriber), as on ROS"

    late = bridge.open(url)                   # joins while the topic is subscribed
    late.wait_for_channels([ROBOT_DESCRIPTION], START_TIMEOUT_S)
    late.subscribe(ROBOT_DESCRIPTION)
    assert late.poll_until(lambda: ROBOT_DESCRIPTION in late.received, RECEIVE_TIMEOUT_S)
    got = deserialize_message(late.received[ROBOT_DESCRIPTION][0].payload, String)
    assert got.data == ros_urdf[0].data


def test_tf_reaches_clients_as_on_ros(ros, bridge):
    if DESCRIPTION_NODE != "robot_state_publisher":
        pytest.skip("no node of this tree publishes /tf yet: robot_state_publisher comes "
                    "with the standard-interfaces work package")
    from tf2_msgs.msg import TFMessage
    url = bridge.start()
    ros.start(DESCRIPTION_NODE)
    ros.start("sim_robot")
    ros_tf: dict[tuple[int, str], tuple] = {}

    def on_tf(msg: TFMessage) -> None:
        for t in msg.transforms:
            r, p = t.transform.rotation, t.transform.translation
            ros_tf[(stamp_ns(t.header.stamp), t.child_frame_id)] = (p.x, p.y, p.z, r.x, r.y,
                                                                    r.z, r.w)
    ros.node.create_subscription(TFMessage, TF, on_tf, qos.RECORDER)
    client = bridge.open(url)
    client.wait_for_channels([TF], START_TIMEOUT_S)
    assert ros.spin_until(lambda: len(ros_tf) > 0, START_TIMEOUT_S)
    client.subscribe(TF)
    assert client.poll_until(lambda: len(client.received.get(TF, [])) >= 50,
                             RECEIVE_TIMEOUT_S)
    got = [deserialize_message(r.payload, TFMessage) for r in client.received[TF]]
    last = max(stamp_ns(t.header.stamp) for m in got for t in m.transforms)
    assert ros.spin_until(lambda: max(k[0] for k in ros_tf) >= last, RECEIVE_TIMEOUT_S)
    first_ros = min(k[0] for k in ros_tf)
    checked = 0
    for msg in got:
        for t in msg.transforms:
            key = (stamp_ns(t.header.stamp), t.child_frame_id)
            if key[0] >= first_ros:
                r, p = t.transform.rotation, t.transform.translation
                assert ros_tf[key] == (p.x, p.y, p.z, r.x, r.y, r.z, r.w)
                checked += 1
    assert checked >= 50


def test_goal_pose_published_by_a_client_moves_the_robot_there(ros, bridge):
    """cdr and json client publishing, a service call and parameters through the bridge."""
    url = bridge.start()
    for name in ("sim_robot", "kinematics_server", "motion_server"):
        ros.start(name)
    kin = Kinematics()
    client = bridge.open(url)
    client.wait_for_channels([JOINT_STATES, GOAL_POSE], START_TIMEOUT_S)
    client.subscribe(JOINT_STATES)
    assert client.poll_until(lambda: len(client.received.get(JOINT_STATES, [])) > 10,
                             RECEIVE_TIMEOUT_S)

    def q() -> np.ndarray:
        return np.array(deserialize_message(client.received[JOINT_STATES][-1].payload,
                                            JointState).position)

    def go(X_goal: np.ndarray, channel: int, payload: bytes) -> None:
        """Send (again every GOAL_RESEND_S until the robot moves: the bridge's new
        publisher may not be matched yet) and wait until the tool settles at X_goal."""
        def settled() -> bool:
            return np.linalg.norm(kin.forward_kinematics(q())[:3, 3] - X_goal[:3, 3]) \
                <= SETTLE_POSITION_TOL_M
        q_start = q()
        for _ in range(int(SETTLE_TIMEOUT_S / GOAL_RESEND_S)):
            client.publish(channel, payload)
            client.poll_for(GOAL_RESEND_S)
            if np.max(np.abs(q() - q_start)) > 1e-3:
                break
        assert client.poll_until(settled, SETTLE_TIMEOUT_S), bridge.proc.tail(40)
        client.poll_for(0.5)
        X = kin.forward_kinematics(q())
        assert np.linalg.norm(X[:3, 3] - X_goal[:3, 3]) <= SETTLE_POSITION_TOL_M
        assert rotation_angle(X[:3, :3], X_goal[:3, :3]) <= SETTLE_ROTATION_TOL_RAD

    X_cdr = kin.forward_kinematics(q()).copy()
    X_cdr[:3, 3] += [0.1, -0.15, -0.1]
    goal = PoseStamped(pose=pose_from_matrix(X_cdr))
    goal.header.frame_id = "base_link"
    go(X_cdr, client.advertise(GOAL_POSE, "geometry_msgs/msg/PoseStamped"),
       serialize(goal))

    X_json = X_cdr.copy()
    X_json[:3, 3] += [-0.05, 0.1, 0.05]
    p = pose_from_matrix(X_json)
    as_json = {"header": {"frame_id": "base_link", "stamp": {"sec": 0, "nsec": 0}},
               "pose": {"position": {"x": p.position.x, "y": p.position.y, "z": p.position.z},
                        "orientation": {"x": p.orientation.x, "y": p.orientation.y,
                                        "z": p.orientation.z, "w": p.orientation.w}}}
    go(X_json, client.advertise(GOAL_POSE, "geometry_msgs/PoseStamped", "json"),
       json.dumps(as_json).encode())

    request = GetPositionFK.Request()
    request.robot_state.position = q().tolist()
    response = deserialize_message(client.call_service(COMPUTE_FK, serialize(request)),
                                   GetPositionFK.Response)
    X_fk = matrix_from_pose(response.pose_stamped[0].pose)
    np.testing.assert_allclose(X_fk, kin.forward_kinematics(q()), atol=1e-9)
    assert client.services[COMPUTE_FK]["type"] == "kr6_interfaces/srv/GetPositionFK"

    params = client.get_parameters(["/sim_robot.clock", "/sim_robot.publish_rate"])
    assert params == {"/sim_robot.clock": "realtime", "/sim_robot.publish_rate": 250.0}
    after = client.set_parameters({"/sim_robot.clock": "fast"})    # read-only: refused
    assert after == {"/sim_robot.clock": "realtime"}


class Reader(threading.Thread):
    """Reads one client on its own thread until ``stop`` is set (the test thread spins
    ROS meanwhile)."""

    def __init__(self, client: FoxgloveClient, stop: threading.Event) -> None:
        super().__init__(daemon=True)
        self.client, self.stop, self.error = client, stop, None

    def run(self) -> None:
        try:
            while not self.stop.is_set():
                self.client.poll(POLL_S)
        except Exception as exc:        # noqa: BLE001 -- reported by the test thread
            self.error = exc


class Bulk:
    """``/bulk`` from the test: std_msgs/String of ``BULK_BYTES``, numbered from 0."""

    def __init__(self, ros: RosTestSession) -> None:
        self.publisher = ros.node.create_publisher(String, BULK_TOPIC, qos.STATE_CONSUMER)
        self.sent = 0

    def publish(self) -> None:
        self.publisher.publish(String(data=f"{self.sent:09d}".ljust(BULK_BYTES, "x")))
        self.sent += 1


def bulk_number(payload: bytes) -> int:
    return int(deserialize_message(payload, String).data[:9])


def bulk_numbers(client: FoxgloveClient) -> list[int]:
    return [bulk_number(r.payload) for r in client.received.get(BULK_TOPIC, [])]


def newest_bulk(client: FoxgloveClient) -> int:
    """The number of the newest /bulk the client received (-1: none)."""
    received = client.received.get(BULK_TOPIC)
    return bulk_number(received[-1].payload) if received else -1


def got_last(client: FoxgloveClient, bulk: Bulk) -> bool:
    return newest_bulk(client) == bulk.sent - 1


def until_received(ros: RosTestSession, bulk: Bulk, clients: list[FoxgloveClient],
                   bridge_log: Callable[[], str], since: int = 0,
                   timeout_s: float = RECEIVE_TIMEOUT_S) -> None:
    """Once the bridge's /bulk subscription is matched, publish /bulk until every client
    got one numbered ``since`` or later (bounded waits)."""
    assert ros.spin_until(lambda: bulk.publisher.get_subscription_count() > 0,
                          START_TIMEOUT_S), f"the bridge did not subscribe /bulk\n{bridge_log()}"
    deadline = time.monotonic() + timeout_s
    while not all(newest_bulk(c) >= since for c in clients):
        assert time.monotonic() < deadline, f"/bulk {since}.. not through the bridge " \
            f"within {timeout_s} s: sent {bulk.sent}, newest received " \
            f"{[newest_bulk(c) for c in clients]}\n{bridge_log()}"
        bulk.publish()
        for client in clients:
            client.poll_until(lambda: newest_bulk(client) >= since, BULK_PERIOD_S)


def stall(ros: RosTestSession, bulk: Bulk, readers: list[FoxgloveClient],
          warmup_s: float = 0.0) -> tuple[int, int]:
    """Only ``readers`` read (each on a thread) while /bulk goes out every BULK_PERIOD_S
    and the test node spins; returns the SLOW_S interval (``time.time_ns()``) that
    follows ``warmup_s`` (in which the readers and the node work off what came before).
    """
    stop = threading.Event()
    threads = [Reader(client, stop) for client in readers]
    for thread in threads:
        thread.start()
    start = next_bulk = time.monotonic()
    t0 = 0
    while (now := time.monotonic()) < start + warmup_s + SLOW_S:
        if not t0 and now >= start + warmup_s:
            t0 = time.time_ns()
        if now >= next_bulk:
            bulk.publish()
            next_bulk += BULK_PERIOD_S
        ros.executor.spin_once(timeout_sec=0.001)
    t1 = time.time_ns()
    stop.set()
    for thread in threads:
        thread.join(timeout=JOIN_TIMEOUT_S)
        assert not thread.is_alive() and thread.error is None, thread.error
    return t0, t1


def drain(client: FoxgloveClient) -> None:
    """Read until nothing has come for QUIET_S (bounded): what is left reaches it."""
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    quiet_since = time.monotonic()
    while time.monotonic() - quiet_since < QUIET_S:
        assert time.monotonic() < deadline, f"still receiving after {DRAIN_TIMEOUT_S} s"
        if client.poll(QUIET_S):
            quiet_since = time.monotonic()


def test_a_slow_client_does_not_reduce_the_rate_another_receives(ros, bridge):
    """While one client reads nothing for SLOW_S (and loses messages meanwhile), another
    receives /joint_states at the rate the publisher sends: judged against an in-test ROS
    subscriber over the same interval, never against wall time."""
    url = bridge.start(f"client_queue_size:={SMALL_QUEUE}")
    ros.start("sim_robot")
    reference: list[tuple[int, int]] = []          # (receive time, stamp), ns
    ros.node.create_subscription(JointState, JOINT_STATES, lambda m: reference.append(
        (time.time_ns(), stamp_ns(m.header.stamp))), qos.RECORDER)
    bulk = Bulk(ros)
    fast, slow = bridge.open(url), bridge.open(url, max_queue=1)
    assert ros.spin_until(lambda: bool(reference), PUBLISHER_TIMEOUT_S), \
        "sim_robot published no /joint_states"
    fast.wait_for_channels([JOINT_STATES], START_TIMEOUT_S)
    fast.subscribe(JOINT_STATES)
    slow.wait_for_channels([JOINT_STATES, BULK_TOPIC], START_TIMEOUT_S)
    slow.subscribe(JOINT_STATES)
    slow.subscribe(BULK_TOPIC)
    # the bridge subscribes on ROS when a client does: wait until that reader is seen,
    # reading both clients meanwhile (a subscription refused with "Unknown channel ID"
    # is sent again only when the client reads that status)
    def bridge_reader_seen() -> bool:
        for client in (fast, slow):
            client.poll(0.0)
        return ros.node.count_subscribers(JOINT_STATES) >= 2
    assert ros.spin_until(bridge_reader_seen, START_TIMEOUT_S), f"the bridge did not " \
        f"subscribe {JOINT_STATES}\n{bridge.proc.tail(40)}"
    assert fast.poll_until(lambda: JOINT_STATES in fast.received, RECEIVE_TIMEOUT_S), \
        bridge.proc.tail(40)
    until_received(ros, bulk, [slow], lambda: bridge.proc.tail(40))
    assert slow.poll_until(lambda: JOINT_STATES in slow.received, RECEIVE_TIMEOUT_S)
    first_bulk = bulk.sent

    t0, t1 = stall(ros, bulk, [fast], WARMUP_S)   # the slow client reads nothing meanwhile
    window = [deserialize_message(r.payload, JointState) for r in
              fast.received[JOINT_STATES] if t0 <= r.receive_ns <= t1]
    stamps = [stamp_ns(s.header.stamp) for s in window]
    published = [stamp for t, stamp in reference if t0 <= t <= t1]
    assert len(published) >= MIN_MESSAGES, "the publisher hardly sent: nothing was judged"
    assert contiguous(stamps), "the fast client missed a message"
    assert len(window) >= (1 - RATE_TOL) * len(published), (len(window), len(published))
    # Still served: a /bulk sent from now reaches it (while it works off its backlog,
    # /joint_states keep filling its queue, which may drop even the stall's last /bulk).
    stalled = bulk.sent
    until_received(ros, bulk, [slow], lambda: bridge.proc.tail(40), since=stalled,
                   timeout_s=DRAIN_TIMEOUT_S)
    received = set(bulk_numbers(slow))
    lost = sum(n not in received for n in range(first_bulk, stalled))
    print(f"fast client: {len(window)} of the {len(published)} /joint_states published "
          f"in {SLOW_S} s; the slow client lost {lost} of {stalled - first_bulk}")
    assert lost > 0, "the slow client lost nothing: its queue never filled"


def test_a_client_that_stops_reading_loses_its_oldest_and_the_bridge_counts_a_lower_bound(
        ros, bridge):
    """A client that reads nothing for SLOW_S loses its oldest messages, the other client
    nothing, and the bridge's status counts the loss -- as a lower bound only:
    foxglove-sdk 0.30.3 drops without telling how many (README, "Back-pressure"), so the
    count is one per overflow report (at most one per 30 s), checked against what the
    client really did not receive (it counts its messages; sent = published)."""
    url = bridge.start(f"client_queue_size:={SMALL_QUEUE}")
    statuses: list[dict[str, str]] = []
    ros.node.create_subscription(DiagnosticArray, names.BRIDGE_STATUS, lambda m: statuses.append(
        {v.key: v.value for v in m.status[0].values}), qos.STATE)
    bulk = Bulk(ros)
    fast, slow = bridge.open(url), bridge.open(url, max_queue=1)
    for client in (fast, slow):
        client.wait_for_channels([BULK_TOPIC], START_TIMEOUT_S)
        client.subscribe(BULK_TOPIC)
    until_received(ros, bulk, [fast, slow], lambda: bridge.proc.tail(40))
    first = bulk.sent                              # both clients receive from here on

    stall(ros, bulk, [fast])
    assert fast.poll_until(lambda: got_last(fast, bulk), DRAIN_TIMEOUT_S)
    drain(slow)
    got_fast = [n for n in bulk_numbers(fast) if n >= first]
    assert got_fast == list(range(first, bulk.sent)), "the other client lost messages"
    got = [n for n in bulk_numbers(slow) if n >= first]
    assert got == sorted(set(got)), "duplicated or out of order"
    missing = sorted(set(range(first, bulk.sent)) - set(got))
    not_received = len(missing)
    assert not_received > 0, "the slow client lost nothing: its queue never filled"
    # Its oldest were dropped: one block, and the newest (its full queue) arrived.
    assert missing == list(range(missing[0], missing[-1] + 1)), missing
    assert sum(n > missing[-1] for n in got) >= SMALL_QUEUE, (missing[-1], got[-3:])

    assert ros.spin_until(lambda: len(statuses) > 0 and int(
        statuses[-1]["lost_messages_at_least"]) > 0, STATUS_TIMEOUT_S), bridge.proc.tail(40)
    counted = int(statuses[-1]["lost_messages_at_least"])
    print(f"slow client: {not_received} of {bulk.sent - first} not received; "
          f"the bridge counted at least {counted}")
    assert 1 <= counted <= not_received
    slow_clients = statuses[-1]["slow_clients"].split(",")
    assert "{}:{}".format(*slow.ws.local_address[:2]) in slow_clients
    assert "{}:{}".format(*fast.ws.local_address[:2]) not in slow_clients
