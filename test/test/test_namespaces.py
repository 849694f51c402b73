"""System tests of namespaced stacks (issue 14): two robots on one domain keep apart,
each in its namespace with prefixed frames placed in ``world``; the un-namespaced stack
keeps the contract's names, written out here."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from moveit_msgs.msg import MoveItErrorCodes
from moveit_msgs.srv import GetPositionFK as MoveItGetPositionFK
from nav_msgs.msg import Path
from rclpy.action import (get_action_client_names_and_types_by_node,
                          get_action_server_names_and_types_by_node)
from rclpy.node import NodeNameNonExistentError
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kr6_description.poses import (pose_from_position_quaternion, rotation_angle,
                                   rotation_from_rpy)
from kr6_description.ros import names, qos
from kr6_description.ros.client import call_service
from kr6_description.ros.conversions import matrix_from_pose, pose_from_matrix
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import GetInverseDynamics, GetPositionFK, GetPositionIK
from kr6_kinematics.kinematics import Kinematics
from kr6_system_tests.foxglove_client import FoxgloveClient, FoxgloveClientError, bridge_url
from kr6_system_tests.harness import ros_test_session

START_TIMEOUT_S = 60.0
CALL_TIMEOUT_S = 10.0
BRIDGE_CALL_ATTEMPTS = 3
SETTLE_TIMEOUT_S = 15.0
SETTLE_POSITION_TOL_M = 0.5e-3
SETTLE_ROTATION_TOL_RAD = 1e-3
STILL_TOL_RAD = 1e-4
FRAME_TOL = 1e-9
#: base_link of each robot in world: x y z (m) roll pitch yaw (rad).
BASES = {"/robot1": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
         "/robot2": [1.5, -0.5, 0.0, 0.0, 0.0, math.pi / 2]}
ROBOT_NODES = ("robot_state_publisher", "kinematics_server", "sim_robot", "motion_server")
Q_PROBE = [0.3, -0.4, 0.5, 0.6, -0.7, 0.8]
#: Endpoints outside any namespace that every node has (ROS's own) or shares (tf).
GLOBAL_TOPICS = {"/rosout", "/parameter_events", names.TF, names.TF_STATIC, names.CLOCK}

#: The un-namespaced contract, node by node (the README's table), as literal names.
ROOT_CONTRACT = {
    "robot_state_publisher": {
        "publishers": {"/robot_description", "/tf", "/tf_static"},
        "subscriptions": {"/joint_states"}},
    "kinematics_server": {
        "services": {"/kr6/compute_fk", "/kr6/compute_ik", "/compute_fk", "/compute_ik"}},
    "dynamics_server": {"services": {"/kr6/compute_inverse_dynamics"}},
    "sim_robot": {
        "publishers": {"/joint_states", "/kr6/sim/status",
                       "/joint_trajectory_controller/controller_state"},
        "subscriptions": {"/kr6/effort_command", "/joint_trajectory_controller/joint_trajectory"},
        "services": {"/kr6/sim/reset", "/kr6/sim/set_state",
                     "/joint_trajectory_controller/query_state",
                     "/controller_manager/list_controllers",
                     "/controller_manager/switch_controller"},
        "action_servers": {"/joint_trajectory_controller/follow_joint_trajectory"}},
    "motion_server": {
        "publishers": {"/joint_trajectory_controller/joint_trajectory",
                       "/kr6/planned_trajectory", "/kr6/planned_tool_path"},
        # /joint_states only from a goal on (STATES_KEEP_S after the last motion)
        "subscriptions": {"/kr6/goal_pose"},
        "action_servers": {"/kr6/execute_motion"}},
}


def _endpoints(node, name: str, namespace: str) -> dict[str, set[str]]:
    """The names of a node's endpoints by kind, from the graph (ROS's own parameter
    services and hidden action topics left out)."""
    def plain(pairs) -> set[str]:
        return {n for n, _types in pairs if "/_action/" not in n}
    own = f"{namespace.rstrip('/')}/{name}/"
    try:
        services = plain(node.get_service_names_and_types_by_node(name, namespace))
        return {
            "publishers": plain(node.get_publisher_names_and_types_by_node(name, namespace)),
            "subscriptions": plain(node.get_subscriber_names_and_types_by_node(name,
                                                                              namespace)),
            "services": {s for s in services if not s.startswith(own)},
            "action_servers": plain(get_action_server_names_and_types_by_node(
                node, name, namespace)),
            "action_clients": plain(get_action_client_names_and_types_by_node(
                node, name, namespace)),
        }
    except NodeNameNonExistentError:        # not discovered yet
        return {}


def _contains(have: dict[str, set[str]], want: dict[str, set[str]]) -> bool:
    return all(names_ <= have.get(kind, set()) for kind, names_ in want.items())


def _tf_pose(tree: dict[str, tuple[str, np.ndarray]], frame: str, root: str) -> np.ndarray:
    X = np.eye(4)
    while frame != root:
        parent, X_pc = tree[frame]
        X, frame = X_pc @ X, parent
    return X


def _transform(t) -> np.ndarray:
    p, r = t.transform.translation, t.transform.rotation
    return pose_from_position_quaternion(np.array([p.x, p.y, p.z]),
                                         np.array([r.x, r.y, r.z, r.w]))


def test_the_root_stack_keeps_the_contract_names(ros):
    """Without a namespace every node has exactly today's names, and its frames are
    unprefixed with no world frame."""
    procs = {name: ros.start(name) for name in ROOT_CONTRACT}
    # A /tf reader, as a tf2 listener: robot_state_publisher subscribes to /joint_states
    # only while /tf has one (test_robot_state_publisher.py).
    ros.node.create_subscription(TFMessage, names.TF, lambda _m: None, qos.TF)
    static: dict[str, tuple[str, np.ndarray]] = {}
    ros.node.create_subscription(TFMessage, names.TF_STATIC, lambda m: static.update(
        {t.child_frame_id: (t.header.frame_id, _transform(t)) for t in m.transforms}),
        qos.TF_STATIC_LISTENER)

    def complete() -> bool:
        return all(_contains(_endpoints(ros.node, n, "/"), want)
                   for n, want in ROOT_CONTRACT.items()) and "tool0" in static
    ok = ros.spin_until(lambda: complete() or not all(p.alive() for p in procs.values()),
                        START_TIMEOUT_S)
    missing = {n: {k: v - _endpoints(ros.node, n, "/").get(k, set()) for k, v in want.items()}
               for n, want in ROOT_CONTRACT.items()}
    assert ok and complete(), f"missing: {missing}\n" + "\n".join(
        f"--- {n}\n{p.tail()}" for n, p in procs.items())
    model = Kinematics().model
    assert {parent for parent, _X in static.values()} <= {"link_6", model.flange_frame}
    assert "world" not in {parent for parent, _X in static.values()}
    assert set(static) == {model.flange_frame, model.tool_frame, *model.tools}


class Cell:
    """Two namespaced stacks on one domain, and this test's view of each robot."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.kin = Kinematics()
        self.procs = {}
        for ns, base in BASES.items():
            for name in ROBOT_NODES + (("dynamics_server",) if ns == "/robot1" else ()):
                ros_args = ["-r", f"__ns:={ns}"]
                if name == "robot_state_publisher":
                    ros_args += ["-p", f"base_pose:={base}"]
                self.procs[f"{ns}/{name}"] = ros.start(name, ros_args=ros_args,
                                                       log_dir=ros.log_dir / ns.strip("/"))
        self.states: dict[str, list[JointState]] = {ns: [] for ns in BASES}
        self.goal_pubs = {}
        for ns in BASES:
            ros.node.create_subscription(JointState, names.resolve(names.JOINT_STATES, ns),
                                         self.states[ns].append, qos.STATE)
            self.goal_pubs[ns] = ros.node.create_publisher(
                PoseStamped, names.resolve(names.GOAL_POSE, ns), qos.COMMAND)
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.tf: dict[str, tuple[str, np.ndarray]] = {}
        ros.node.create_subscription(TFMessage, names.TF_STATIC, self._on_static,
                                     qos.TF_STATIC_LISTENER)
        ros.node.create_subscription(TFMessage, names.TF, self._on_tf, qos.TF)
        ok = ros.spin_until(lambda: self.ready() or not self.alive(), START_TIMEOUT_S)
        assert ok and self.alive(), f"not ready: {'; '.join(self.missing())}\n{self.logs()}"

    def _on_static(self, msg: TFMessage) -> None:
        self.static.update({t.child_frame_id: (t.header.frame_id, _transform(t))
                            for t in msg.transforms})

    def _on_tf(self, msg: TFMessage) -> None:
        self.tf.update({t.child_frame_id: (t.header.frame_id, _transform(t))
                        for t in msg.transforms})

    def ready(self) -> bool:
        return not self.missing()

    def missing(self) -> list[str]:
        """What this client has not yet seen of each robot (empty: the cell is ready)."""
        missing = []
        for ns in BASES:
            prefix = ns.strip("/")
            if len(self.states[ns]) <= 10:
                missing.append(f"{ns}: {len(self.states[ns])} joint states")
            if self.goal_pubs[ns].get_subscription_count() == 0:
                missing.append(f"{ns}: no goal pose subscriber")
            if f"{prefix}/tool0" not in self.static:
                missing.append(f"{ns}: no static {prefix}/tool0")
            if f"{prefix}/link_6" not in self.tf:
                missing.append(f"{ns}: no /tf of {prefix}/link_6")
        return missing

    def alive(self) -> bool:
        return all(p.alive() for p in self.procs.values())

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{p.tail()}" for n, p in self.procs.items())

    def q(self, ns: str) -> np.ndarray:
        return np.array(self.states[ns][-1].position)

    def call(self, srv_type, name: str, ns: str, request):
        client = self.ros.node.create_client(srv_type, names.resolve(name, ns),
                                             qos_profile=qos.SERVICES)
        try:
            return call_service(self.ros.executor, client, request, CALL_TIMEOUT_S)
        finally:
            self.ros.node.destroy_client(client)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    with ros_test_session(tmp_path_factory.mktemp("namespaces") / "logs") as ros:
        c = Cell(ros)
        yield c
        assert c.alive(), c.logs()


def test_every_endpoint_of_a_namespaced_node_is_under_its_namespace(cell):
    for key in cell.procs:
        ns, node = key.rsplit("/", 1)
        want = {kind: {n if n in GLOBAL_TOPICS else ns + n for n in names_}
                for kind, names_ in ROOT_CONTRACT[node].items()}
        cell.ros.spin_until(lambda: _contains(_endpoints(cell.ros.node, node, ns), want),
                            START_TIMEOUT_S)
        have = _endpoints(cell.ros.node, node, ns)
        assert _contains(have, want), f"{key}: {have} lacks {want}\n{cell.logs()}"
        outside = {n for kind in have.values() for n in kind
                   if not n.startswith(f"{ns}/") and n not in GLOBAL_TOPICS}
        assert not outside, f"{key} has endpoints outside {ns}: {outside}"


def test_frames_are_prefixed_and_placed_in_world(cell):
    """world -> robotN/base_link at each robot's base pose; robotN/tool0 in world is
    that pose times the robot's FK of its own joint states."""
    for ns, base in BASES.items():
        prefix = ns.strip("/") + "/"
        parent, X_WB = cell.static[prefix + "base_link"]
        assert parent == "world"
        np.testing.assert_allclose(X_WB[:3, 3], base[:3], atol=FRAME_TOL)
        np.testing.assert_allclose(X_WB[:3, :3], rotation_from_rpy(np.array(base[3:])),
                                   atol=FRAME_TOL)
        assert cell.tf[prefix + "link_1"][0] == prefix + "base_link"
        assert cell.static[prefix + "tool0"][0] == prefix + "flange"
        tree = {**cell.static, **cell.tf}
        X_WT = _tf_pose(tree, prefix + "tool0", "world")
        np.testing.assert_allclose(X_WT, X_WB @ cell.kin.forward_kinematics(cell.q(ns)),
                                   atol=1e-3)


def test_fk_and_ik_answer_per_namespace_in_its_frame(cell):
    q = np.array(Q_PROBE)
    for ns in BASES:
        base = ns.strip("/") + "/base_link"
        fk = cell.call(GetPositionFK, names.COMPUTE_FK, ns,
                       GetPositionFK.Request(robot_state=JointState(position=list(q))))
        assert fk.error_code.val == ErrorCodes.SUCCESS, fk.message
        assert fk.pose_stamped[0].header.frame_id == base
        X = matrix_from_pose(fk.pose_stamped[0].pose)
        np.testing.assert_allclose(X, cell.kin.forward_kinematics(q), atol=1e-12)
        ik_req = GetPositionIK.Request(seed_state=JointState(position=list(q)))
        ik_req.pose_stamped.header.frame_id = base
        ik_req.pose_stamped.pose = fk.pose_stamped[0].pose
        ik = cell.call(GetPositionIK, names.COMPUTE_IK, ns, ik_req)
        assert ik.error_code.val == ErrorCodes.SUCCESS, ik.message
        np.testing.assert_allclose(ik.solution.position, q, atol=1e-9)
        other = [n for n in BASES if n != ns][0].strip("/") + "/base_link"
        ik_req.pose_stamped.header.frame_id = other
        refused = cell.call(GetPositionIK, names.COMPUTE_IK, ns, ik_req)
        assert refused.error_code.val == ErrorCodes.FRAME_TRANSFORM_FAILURE, refused.message
        moveit = MoveItGetPositionFK.Request(fk_link_names=["tool0"])
        moveit.robot_state.joint_state = JointState(name=list(cell.kin.model.joint_names),
                                                    position=list(q))
        res = cell.call(MoveItGetPositionFK, names.MOVEIT_COMPUTE_FK, ns, moveit)
        assert res.error_code.val == MoveItErrorCodes.SUCCESS
        assert res.pose_stamped[0].header.frame_id == base
    dyn = cell.call(GetInverseDynamics, names.COMPUTE_INVERSE_DYNAMICS, "/robot1",
                    GetInverseDynamics.Request(position=list(q)))
    assert dyn.error_code.val == ErrorCodes.SUCCESS, dyn.message


def test_a_goal_pose_moves_only_its_robot(cell):
    mover, other = "/robot1", "/robot2"
    q_other = cell.q(other)
    paths: list[Path] = []
    cell.ros.node.create_subscription(Path, names.resolve(names.PLANNED_TOOL_PATH, mover),
                                      paths.append, qos.LATCHED)
    X_goal = cell.kin.forward_kinematics(cell.q(mover)).copy()
    X_goal[:3, 3] += [0.1, -0.15, -0.1]
    msg = PoseStamped(pose=pose_from_matrix(X_goal))
    msg.header.frame_id = "base_link"                  # robot1's frame is robot1/base_link
    cell.goal_pubs[mover].publish(msg)
    msg.header.frame_id = mover.strip("/") + "/base_link"
    cell.goal_pubs[mover].publish(msg)

    def tool0() -> np.ndarray:
        return cell.kin.forward_kinematics(cell.q(mover))
    assert cell.ros.spin_until(lambda: np.linalg.norm(tool0()[:3, 3] - X_goal[:3, 3])
                               <= SETTLE_POSITION_TOL_M, SETTLE_TIMEOUT_S), cell.logs()
    cell.ros.spin_for(0.3)
    assert rotation_angle(tool0()[:3, :3], X_goal[:3, :3]) <= SETTLE_ROTATION_TOL_RAD
    np.testing.assert_allclose(cell.q(other), q_other, atol=STILL_TOL_RAD)
    assert cell.ros.spin_until(lambda: bool(paths), CALL_TIMEOUT_S)
    assert len(paths) == 1, "the goal in base_link was refused, only robot1/base_link's ran"
    assert paths[-1].header.frame_id == "robot1/base_link"
    np.testing.assert_allclose(matrix_from_pose(paths[-1].poses[-1].pose)[:3, 3],
                               X_goal[:3, 3], atol=1e-6)


def test_the_bridge_forwards_every_robots_topics_services_and_parameters(cell):
    """One un-namespaced foxglove_bridge serves the whole cell: each robot's
    /robotN/joint_states as a channel, /robotN/kr6/compute_fk as a service, and the
    namespaced nodes' parameters by their full names."""
    proc = cell.ros.start("foxglove_bridge", ["-p", "port:=0"])
    client = FoxgloveClient.open(bridge_url(proc.log_path, START_TIMEOUT_S, proc.alive))
    try:
        topics = [names.resolve(names.JOINT_STATES, ns) for ns in BASES]
        client.wait_for_channels(topics, START_TIMEOUT_S)
        for topic in topics:
            client.subscribe(topic)
        assert client.poll_until(lambda: all(len(client.received.get(t, [])) > 10
                                             for t in topics), START_TIMEOUT_S), proc.tail()
        for ns, topic in zip(BASES, topics):
            last = deserialize_message(client.received[topic][-1].payload, JointState)
            np.testing.assert_allclose(last.position, cell.q(ns), atol=1e-3)
        request = GetPositionFK.Request()
        request.robot_state.position = Q_PROBE
        for attempt in range(BRIDGE_CALL_ATTEMPTS):
            try:        # the bridge's first request may be lost before its client matched
                payload = client.call_service(names.resolve(names.COMPUTE_FK, "/robot2"),
                                              serialize_message(request), CALL_TIMEOUT_S)
                break
            except FoxgloveClientError:
                if attempt + 1 == BRIDGE_CALL_ATTEMPTS:
                    raise
        response = deserialize_message(payload, GetPositionFK.Response)
        assert response.pose_stamped[0].header.frame_id == "robot2/base_link"
        prefix = "/robot2/robot_state_publisher."
        wanted = [prefix + "frame_prefix", prefix + "world_frame"]
        deadline = time.monotonic() + START_TIMEOUT_S
        params = client.get_parameters(wanted, CALL_TIMEOUT_S)
        while not params and time.monotonic() < deadline:   # the bridge waits 1 s per call
            params = client.get_parameters(wanted, CALL_TIMEOUT_S)
        assert params == {prefix + "frame_prefix": "robot2/", prefix + "world_frame": "world"}
    finally:
        client.close()
    assert proc.alive(), proc.tail()
