"""System tests of foxglove_bridge: a Foxglove protocol client against real node processes.

Each test starts the bridge on a free port (``port:=0``, the URL read from its log) and
the nodes it needs on a private domain; the client speaks ``foxglove.sdk.v1`` as the
Foxglove app does (:mod:`kr6_system_tests.foxglove_client`) and every message it gets
is decoded with rclpy and checked against what an in-test ROS node receives.
"""

from __future__ import annotations

import json
import time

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
SLOW_S = 5.0
RATE_TOL = 0.01
SETTLE_POSITION_TOL_M = 0.5e-3
SETTLE_ROTATION_TOL_RAD = 1e-3
BULK_BYTES = 64 * 1024
BULK_TIMEOUT_S = 20.0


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


def test_a_slow_client_does_not_reduce_the_rate_another_receives(ros, bridge):
    url = bridge.start()
    ros.start("sim_robot")
    fast, slow = bridge.open(url), bridge.open(url, max_queue=1)
    for client in (fast, slow):
        client.wait_for_channels([JOINT_STATES], START_TIMEOUT_S)
        client.subscribe(JOINT_STATES)
    for client in (fast, slow):
        assert client.poll_until(lambda: len(client.received.get(JOINT_STATES, [])) >
                                 50, RECEIVE_TIMEOUT_S)
    start = len(fast.received[JOINT_STATES])
    fast.poll_for(SLOW_S)                         # the slow client reads nothing meanwhile
    window = decoded_states(fast)[start:]
    stamps = np.array([stamp_ns(s.header.stamp) for s in window])
    expected = round((stamps[-1] - stamps[0]) / JOINT_STATE_PERIOD_NS) + 1
    # Every message published while the other client did not read arrived, in order:
    # the rate this client receives is the publish rate.
    assert len(window) == expected and contiguous(stamps)
    assert (stamps[-1] - stamps[0]) * 1e-9 >= (1 - RATE_TOL) * SLOW_S - 0.1
    before = len(slow.received[JOINT_STATES])
    slow.poll_for(1.0)                            # still connected, still served
    assert len(slow.received[JOINT_STATES]) > before


def test_a_client_that_does_not_read_loses_its_oldest_and_the_loss_is_reported(ros, bridge):
    url = bridge.start("client_queue_size:=20")
    bulk = ros.node.create_publisher(String, "/bulk", qos.STATE)
    statuses: list[dict[str, str]] = []
    ros.node.create_subscription(DiagnosticArray, names.BRIDGE_STATUS, lambda m: statuses.append(
        {v.key: v.value for v in m.status[0].values}), qos.STATE)
    slow = bridge.open(url, max_queue=1)
    slow.wait_for_channels(["/bulk"], START_TIMEOUT_S)
    slow.subscribe("/bulk")
    payload = String(data="x" * BULK_BYTES)

    def reported() -> bool:
        return bool(statuses) and int(statuses[-1]["slow_client_reports"]) > 0
    deadline = time.monotonic() + BULK_TIMEOUT_S
    while not reported() and time.monotonic() < deadline:
        bulk.publish(payload)
        ros.executor.spin_once(timeout_sec=0.001)
    assert reported(), bridge.proc.tail(40)
    host, port = slow.ws.local_address[:2]
    assert f"{host}:{port}" in statuses[-1]["slow_clients"].split(",")
