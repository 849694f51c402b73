"""The interface packages vendored under compat/ are the releases ROS 2 Jazzy ships, byte
for byte, and the workspace builds them to the type hashes (RIHS01) of an apt-installed
Jazzy.

Where the pinned values come from
---------------------------------
Releases: ros/rosdistro ``jazzy/distribution.yaml`` pins control_msgs 5.9.0-1,
moveit_msgs 2.6.0-1, octomap_msgs 2.0.1-1 and object_recognition_msgs 2.0.0-5; the Jazzy
debs are built from the tags ``release/jazzy/<package>/<version>`` of
ros2-gbp/<package>-release. ``UPSTREAM_TREES`` are the git tree ids of those packages at
those tags (control_msgs: the ``control_msgs`` folder of ``upstream/5.9.0``, the import of
ros-controls/control_msgs 5.9.0; moveit_msgs: also the tree of moveit/moveit_msgs tag
2.6.0). control_msgs 5.9.0 has the same definitions as 5.8.0 (the ``jazzy`` branch head
the mirror holds): it only drops two linter test dependencies.

controller_manager_msgs (ros-controls/ros2_control, for sim_robot's controller_manager
services): the stored snapshot of ros/rosdistro (2026-08-22) pins ros2_control 4.47.0-1,
but the newest tag the stored ros2-gbp/ros2_control-release holds is
``release/jazzy/controller_manager_msgs/4.46.0-1``, so 4.46.0 is vendored; its tree equals
that of the ``jazzy`` branch head of ros-controls/ros2_control as stored (2026-08-07,
version 4.46.0). Whether 4.47.0 changed a definition could not be checked here, and no
public file with apt-built type hashes of controller_manager_msgs was found: none is
pinned below (the tree id pins the definitions the hashes are computed from).

Type hashes: none of these values is computed here or by a re-implementation of rosidl's
algorithm. Each was read from public files that a rosidl build against an apt-installed
Jazzy produced (``/opt/ros/jazzy`` in their generator arguments):

* ``[BR]`` Brainiac11/ros2-coding, control_msgs built from source against
  ``/opt/ros/jazzy`` (``build/control_msgs/rosidl_generator_c__arguments.json``):
  ``build/control_msgs/rosidl_generator_type_description/control_msgs/action/
  FollowJointTrajectory.json`` and ``.../msg/JointTrajectoryControllerState.json``.
* ``[PE]`` Peru00/Bracu_Alter_2026, moveit_msgs built against ``/opt/ros/jazzy``
  including apt's octomap_msgs and object_recognition_msgs
  (``build/moveit_msgs/rosidl_generator_type_description__arguments.json``):
  ``install/moveit_msgs/share/moveit_msgs/srv/GetPositionFK.json`` and
  ``build/moveit_msgs/rosidl_generator_type_description/moveit_msgs/srv/GetPositionIK.json``
  (their ``type_hashes`` lists also carry MoveItErrorCodes, RobotState, PositionIKRequest
  and object_recognition_msgs/ObjectType, the latter from apt's own package).
* ``[OR]`` orka375/moveit2 ``install/moveit_msgs/include/moveit_msgs/moveit_msgs/srv/
  detail/get_position_ik__description.c``: the same GetPositionIK values again.
* ``[TI]`` ``ros2 topic info --verbose`` of a running ros2_control
  JointTrajectoryController (``/arm_joints_controller/controller_state``) and of a
  robot_state_publisher's ``/tf`` in public notes, and a Jazzy rosbag2 ``metadata.yaml``
  recording ``/tf`` (found with the code index, which does not name their repositories).

Over DDS (rmw_fastrtps_cpp, the workspace built without C++ or introspection
typesupports, see compat/python_fastrtps_only.cmake): a peer process serves
GetPositionFK/GetPositionIK, executes a FollowJointTrajectory goal and publishes
JointTrajectoryControllerState, TFMessage and MoveItErrorCodes; the test checks the
content both ways and that the hashes the peer announces (topic discovery data and its
``~/get_type_description`` service) are the upstream values above.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTrajectoryControllerState
from moveit_msgs.msg import MoveItErrorCodes
from moveit_msgs.srv import GetPositionFK, GetPositionIK
from rclpy.action import ActionClient
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectoryPoint
from type_description_interfaces.srv import GetTypeDescription

from kr6_bringup_scripts.processes import NodeProcess
from kr6_description.ros import qos
from kr6_description.ros.client import call_service

import vendored_interfaces_peer as peer

COMPAT = Path(__file__).resolve().parents[2] / "compat"

#: package -> (release vendored, git tree id of the package at that release tag).
UPSTREAM_TREES = {
    "control_msgs": ("5.9.0", "eb2eb93ba34507782b57db44e5a727c4c28a3797"),
    "controller_manager_msgs": ("4.46.0", "61fe09e83ba8b64ee384dde719168aeef833cf5c"),
    "moveit_msgs": ("2.6.0", "65b871ed3c4b87a1d7c000be4a509e102d17f2a4"),
    "octomap_msgs": ("2.0.1", "c36f86760121ed76fa39646bb6ad874e03278e17"),
    "object_recognition_msgs": ("2.0.0", "f07ed4e580efb01a178a87e096c0c020242056e0"),
}

#: (type, RIHS01 of an apt-installed Jazzy, where it was read; see the module docstring).
UPSTREAM_TYPE_HASHES = [
    ("control_msgs/action/FollowJointTrajectory",
     "RIHS01_738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6", "BR"),
    ("control_msgs/action/FollowJointTrajectory_Goal",
     "RIHS01_8a9060704b269608f5a340934cc26e66869dd14bdac29e2e7fd9ec8b9882d205", "BR"),
    ("control_msgs/action/FollowJointTrajectory_Result",
     "RIHS01_8002e99ed2c14c6faa522f2a93c26d744c5982f254f9e98ff9c6f19789bdb220", "BR"),
    ("control_msgs/action/FollowJointTrajectory_FeedbackMessage",
     "RIHS01_80398fcb9674a79081a9906e2ccf0c804dd7cb15e22e362e606ee87186beab71", "BR"),
    ("control_msgs/action/FollowJointTrajectory_SendGoal_Request",
     "RIHS01_179c93691f1f6d1d115881ff88c3917b7cc6eac2ba4bf56766cc7c4389e19ef1", "BR"),
    ("control_msgs/action/FollowJointTrajectory_GetResult_Response",
     "RIHS01_08eefbaa146ce02ba45898d5e99160afd6c4c54a30d159aee0f2ca6035b1580f", "BR"),
    ("control_msgs/msg/JointTolerance",
     "RIHS01_c254f9cece0f3b733017b6990fd46d1326e25242d6b8844398c97d9a88e7d648", "BR"),
    ("control_msgs/msg/JointTrajectoryControllerState",
     "RIHS01_51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480", "BR, TI"),
    ("moveit_msgs/srv/GetPositionFK",
     "RIHS01_2f16ec361a135d84b85a29385abeb9eeb025e39c09038bd6b2826645edc7edad", "PE"),
    ("moveit_msgs/srv/GetPositionFK_Request",
     "RIHS01_03282430a957ca7dd7e8a84b4f13225c39c467ec79efb77d9554e7b8d4cd6055", "PE"),
    ("moveit_msgs/srv/GetPositionFK_Response",
     "RIHS01_a1b88541679d04b392399fb4633adb55afaea22d3d5c38c79ad65f7cae6f4f2c", "PE"),
    ("moveit_msgs/srv/GetPositionIK",
     "RIHS01_054ed6f6f71a09b01b5246c5d80beb4dacc6f444f58df039849c76292933e9e3", "PE, OR"),
    ("moveit_msgs/srv/GetPositionIK_Request",
     "RIHS01_2fc6ac96ee9a8523466c443f06e7c76c47bd3e6b8698edc517ea82cf0b56e747", "PE, OR"),
    ("moveit_msgs/srv/GetPositionIK_Response",
     "RIHS01_e80acd352080518d3498cc09f4dd84e0303e31128237de11d4019c8a5937b19f", "PE, OR"),
    ("moveit_msgs/msg/MoveItErrorCodes",
     "RIHS01_dcda8a9950cf6dd6ac221c2c0d2509f52f136afa0403dd19beacdf07e83e4a07", "PE, OR"),
    ("moveit_msgs/msg/RobotState",
     "RIHS01_7c516dc15713e545cb2836c5ca745fbdcfcc10de4855a41c83e6b4bf1afc3f83", "PE, OR"),
    ("moveit_msgs/msg/PositionIKRequest",
     "RIHS01_200709be614f71f4d11d0bdd672785db28d27f7a10b516d9b961706a0c7f6d7d", "PE, OR"),
    ("moveit_msgs/msg/CollisionObject",
     "RIHS01_74b0acd6d56be032bf4f764b2c2633f50588b5fb2bd71e97206c59052747cf7e", "PE, OR"),
    ("object_recognition_msgs/msg/ObjectType",
     "RIHS01_5eb3ee3976403366d7c50d7dbee8bec96b3bced1e752674a7194a35841632134", "PE, OR"),
    ("tf2_msgs/msg/TFMessage",
     "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087", "TI"),
]


def git_tree_id(path: Path) -> str:
    """The git tree object id of a folder's files (what ``git rev-parse <tag>:<dir>`` prints)."""
    entries = []
    for child in path.iterdir():
        if child.is_dir():
            mode, digest, key = b"40000", bytes.fromhex(git_tree_id(child)), child.name + "/"
        else:
            data = child.read_bytes()
            mode = b"100755" if child.stat().st_mode & 0o111 else b"100644"
            digest = hashlib.sha1(b"blob %d\0" % len(data) + data).digest()
            key = child.name
        entries.append((key, mode + b" " + child.name.encode() + b"\0" + digest))
    body = b"".join(entry for _, entry in sorted(entries))
    return hashlib.sha1(b"tree %d\0" % len(body) + body).hexdigest()


@pytest.mark.parametrize("package", sorted(UPSTREAM_TREES))
def test_vendored_package_is_the_jazzy_release_byte_for_byte(package: str):
    version, tree = UPSTREAM_TREES[package]
    assert git_tree_id(COMPAT / package) == tree, (
        f"compat/{package} differs from its {version} release: restore it with "
        f"`git archive` of the release tag, never edit it")


def installed_type_hashes(type_name: str) -> dict[str, str]:
    """``type_hashes`` of the installed ``share/<pkg>/<kind>/<Name>.json`` (rosidl's output)."""
    package, kind, name = type_name.split("/")
    interface = name.split("_")[0] if kind != "msg" else name
    path = Path(get_package_share_directory(package)) / kind / f"{interface}.json"
    return {entry["type_name"]: entry["hash_string"]
            for entry in json.loads(path.read_text())["type_hashes"]}


@pytest.mark.parametrize("type_name, upstream_hash, source", UPSTREAM_TYPE_HASHES,
                         ids=[t for t, _, _ in UPSTREAM_TYPE_HASHES])
def test_built_type_hash_equals_apt_jazzy(type_name: str, upstream_hash: str, source: str):
    assert installed_type_hashes(type_name)[type_name] == upstream_hash, f"source: {source}"


PEER_SCRIPT = Path(peer.__file__).resolve()
PEER_START_TIMEOUT_S = 20.0
CALL_TIMEOUT_S = 5.0
GOAL_TIMEOUT_S = 10.0
JOINTS = [f"joint_a{i}" for i in range(1, 7)]
SEED_Q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6]


def upstream_hash(type_name: str) -> str:
    return next(h for t, h, _ in UPSTREAM_TYPE_HASHES if t == type_name)


def test_ros_serialization_round_trip_of_vendored_types():
    request = GetPositionIK.Request()
    request.ik_request.group_name = "manipulator"
    request.ik_request.robot_state.joint_state = JointState(name=JOINTS, position=SEED_Q)
    request.ik_request.pose_stamped.pose.orientation.w = 1.0
    request.ik_request.constraints.name = "none"
    back = deserialize_message(serialize_message(request), GetPositionIK.Request)
    assert back == request


@pytest.fixture
def vendored_peer(ros):
    """The peer process on the test's private domain, its FK service ready."""
    proc = NodeProcess.start("vendored_interfaces_peer", [sys.executable, str(PEER_SCRIPT)],
                             ros.lease.env, ros.log_dir)
    ros.processes.append(proc)
    fk = ros.node.create_client(GetPositionFK, peer.FK_SERVICE)
    ros.wait_for_service(fk, proc, PEER_START_TIMEOUT_S)
    return proc, fk


def test_moveit_services_between_processes(ros, vendored_peer):
    proc, fk = vendored_peer
    request = GetPositionFK.Request()
    request.header.frame_id = "base_link"
    request.fk_link_names = ["tool0", "flange"]
    request.robot_state.joint_state = JointState(name=JOINTS, position=SEED_Q)
    res = call_service(ros.executor, fk, request, CALL_TIMEOUT_S)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS
    assert res.error_code.source == peer.NODE_NAME
    assert res.fk_link_names == ["tool0", "flange"]
    assert [p.header.frame_id for p in res.pose_stamped] == ["base_link", "base_link"]
    assert res.pose_stamped[0].pose.position.x == pytest.approx(sum(SEED_Q))

    ik = ros.node.create_client(GetPositionIK, peer.IK_SERVICE)
    ros.wait_for_service(ik, proc, PEER_START_TIMEOUT_S)
    request = GetPositionIK.Request()
    request.ik_request.group_name = "manipulator"
    request.ik_request.ik_link_name = "tool0"
    request.ik_request.robot_state.joint_state = JointState(name=JOINTS, position=SEED_Q)
    res = call_service(ros.executor, ik, request, CALL_TIMEOUT_S)
    assert res.error_code.val == MoveItErrorCodes.SUCCESS
    assert res.error_code.message == "tool0"
    assert list(res.solution.joint_state.name) == JOINTS
    assert list(res.solution.joint_state.position) == SEED_Q
    request.ik_request.group_name = "arm"
    assert call_service(ros.executor, ik, request, CALL_TIMEOUT_S).error_code.val == \
        MoveItErrorCodes.NO_IK_SOLUTION


def test_follow_joint_trajectory_goal_between_processes(ros, vendored_peer):
    proc, _ = vendored_peer
    client = ActionClient(ros.node, FollowJointTrajectory, peer.FJT_ACTION)
    assert ros.spin_until(lambda: client.server_is_ready() or not proc.alive(),
                          PEER_START_TIMEOUT_S), proc.tail()
    goal = FollowJointTrajectory.Goal()
    goal.trajectory.joint_names = JOINTS
    goal.trajectory.points = [JointTrajectoryPoint(positions=[0.1 * k * i for i in range(6)])
                              for k in range(1, 5)]
    goal.trajectory.points[-1].time_from_start.sec = 4
    feedback: list[FollowJointTrajectory.Feedback] = []
    sent = client.send_goal_async(goal, feedback_callback=lambda msg: feedback.append(
        msg.feedback))
    assert ros.spin_until(sent.done, GOAL_TIMEOUT_S), proc.tail()
    handle = sent.result()
    assert handle.accepted
    result = handle.get_result_async()
    assert ros.spin_until(result.done, GOAL_TIMEOUT_S), proc.tail()
    assert result.result().result.error_code == FollowJointTrajectory.Result.SUCCESSFUL
    assert result.result().result.error_string == "4 points"
    assert ros.spin_until(lambda: bool(feedback), GOAL_TIMEOUT_S), proc.tail()
    assert list(feedback[0].joint_names) == JOINTS
    assert list(feedback[0].desired.positions) == list(goal.trajectory.points[-1].positions)
    assert feedback[0].desired.time_from_start.sec == 4
    client.destroy()


def test_announced_type_hashes_are_upstream(ros, vendored_peer):
    """What the peer announces on the wire: discovery data of its publishers and the
    hashes its type description service holds for its services and action."""
    proc, _ = vendored_peer
    received: dict[str, object] = {}
    for topic, msg_type in [(peer.STATE_TOPIC, JointTrajectoryControllerState),
                            (peer.TF_TOPIC, TFMessage), (peer.ERROR_TOPIC, MoveItErrorCodes)]:
        ros.node.create_subscription(msg_type, topic,
                                     lambda msg, t=topic: received.setdefault(t, msg),
                                     qos.STATE)
    assert ros.spin_until(lambda: len(received) == 3 or not proc.alive(),
                          PEER_START_TIMEOUT_S), proc.tail()
    assert received[peer.STATE_TOPIC].speed_scaling_factor == 1.0
    assert received[peer.TF_TOPIC].transforms[0].child_frame_id == "link_1"

    feedback_topic = f"{peer.FJT_ACTION}/_action/feedback"
    announced = {
        "control_msgs/msg/JointTrajectoryControllerState": peer.STATE_TOPIC,
        "tf2_msgs/msg/TFMessage": peer.TF_TOPIC,
        "moveit_msgs/msg/MoveItErrorCodes": peer.ERROR_TOPIC,
        "control_msgs/action/FollowJointTrajectory_FeedbackMessage": feedback_topic,
    }
    for type_name, topic in announced.items():
        infos = ros.node.get_publishers_info_by_topic(topic)
        assert len(infos) == 1, topic
        assert str(infos[0].topic_type_hash) == upstream_hash(type_name), type_name

    describe = ros.node.create_client(GetTypeDescription,
                                      f"/{peer.NODE_NAME}/get_type_description")
    ros.wait_for_service(describe, proc, PEER_START_TIMEOUT_S)
    for type_name in ["moveit_msgs/srv/GetPositionFK", "moveit_msgs/srv/GetPositionIK",
                      "control_msgs/action/FollowJointTrajectory"]:
        request = GetTypeDescription.Request(type_name=type_name,
                                             type_hash=upstream_hash(type_name))
        res = call_service(ros.executor, describe, request, CALL_TIMEOUT_S)
        assert res.successful, f"{type_name}: {res.failure_reason}"
        assert res.type_description.type_description.type_name == type_name
