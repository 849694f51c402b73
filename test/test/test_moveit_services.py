"""System test: MoveIt's /compute_fk and /compute_ik served by kinematics_server, called
over DDS by a client that uses only moveit_msgs types (as pymoveit2 and move_group
clients do)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from moveit_msgs.msg import (AttachedCollisionObject, JointConstraint, MoveItErrorCodes,
                             PositionConstraint)
from moveit_msgs.srv import GetPositionFK, GetPositionIK
from sensor_msgs.msg import JointState

from kr6_description import default_model
from kr6_description.ros import names, qos
from kr6_description.ros.client import call_service
from kr6_description.poses import pose_error, pose_from_floats
from kr6_interfaces.srv import GetPositionIK as Kr6GetPositionIK
from kr6_kinematics.collision import SelfCollisionChecker

SEED = 53
N_POSES = 1000
N_IDENTICAL = 200
CALL_TIMEOUT_S = 10.0
TRANSLATION_TOL = 1e-9
ROTATION_TOL = 1e-9
MODEL = default_model()
JOINTS = list(MODEL.joint_names)
#: The wrist folded into the shoulder: a self-collision whose pose has free solutions.
Q_FOLDED = [0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]


class MoveItClient:
    """/compute_fk and /compute_ik of a kinematics_server, moveit_msgs types only."""

    def __init__(self, ros, proc, namespace: str = "") -> None:
        self.ros = ros
        self.fk_client = ros.node.create_client(GetPositionFK, f"{namespace}/compute_fk",
                                                qos_profile=qos.SERVICES)
        self.ik_client = ros.node.create_client(GetPositionIK, f"{namespace}/compute_ik",
                                                qos_profile=qos.SERVICES)
        ros.wait_for_service(self.fk_client, proc)
        ros.wait_for_service(self.ik_client, proc)

    def fk(self, q, links=("tool0",), frame="base_link") -> GetPositionFK.Response:
        req = GetPositionFK.Request(fk_link_names=list(links))
        req.header.frame_id = frame
        req.robot_state.joint_state = JointState(name=list(JOINTS),
                                                 position=[float(x) for x in q])
        return call_service(self.ros.executor, self.fk_client, req, CALL_TIMEOUT_S)

    def ik_request(self, pose: PoseStamped, seed=None, avoid_collisions=True
                   ) -> GetPositionIK.Request:
        req = GetPositionIK.Request()
        req.ik_request.group_name = "manipulator"
        req.ik_request.pose_stamped = pose
        req.ik_request.avoid_collisions = avoid_collisions
        if seed is not None:
            req.ik_request.robot_state.joint_state = JointState(
                name=list(JOINTS), position=[float(x) for x in seed])
        return req

    def ik(self, req: GetPositionIK.Request) -> GetPositionIK.Response:
        return call_service(self.ros.executor, self.ik_client, req, CALL_TIMEOUT_S)


@pytest.fixture
def server(ros):
    proc = ros.start("kinematics_server")
    client = MoveItClient(ros, proc)
    yield client
    assert proc.alive(), proc.tail()


def _matrix(pose: PoseStamped) -> np.ndarray:
    p, o = pose.pose.position, pose.pose.orientation
    return pose_from_floats(p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def _random_q(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(MODEL.q_min, MODEL.q_max, size=(n, 6))


def test_fk_and_ik_round_trip_a_thousand_random_poses(server):
    """Targets from collision-free random configurations; IK seeded elsewhere with
    avoid_collisions (as pymoveit2 asks); FK of every answer gives the target back."""
    checker = SelfCollisionChecker()
    Q = _random_q(4 * N_POSES, SEED)
    Q = Q[~checker.in_collision_batch(Q)][:N_POSES]
    assert len(Q) == N_POSES
    seeds = _random_q(N_POSES, SEED + 1)
    for q, seed in zip(Q, seeds):
        fk = server.fk(q)
        assert fk.error_code.val == MoveItErrorCodes.SUCCESS, fk.error_code.message
        target = fk.pose_stamped[0]
        assert target.header.frame_id == "base_link"
        ik = server.ik(server.ik_request(target, seed))
        assert ik.error_code.val == MoveItErrorCodes.SUCCESS, ik.error_code.message
        solution = ik.solution.joint_state
        assert list(solution.name) == JOINTS
        assert not checker.in_collision(np.array(solution.position))
        back = server.fk(solution.position)
        error = pose_error(_matrix(back.pose_stamped[0]), _matrix(target))
        assert error.translation <= TRANSLATION_TOL and error.rotation <= ROTATION_TOL


def test_the_answer_is_bit_identical_to_kr6_compute_ik(ros, server):
    kr6 = ros.node.create_client(Kr6GetPositionIK, names.COMPUTE_IK)
    ros.wait_for_service(kr6)
    Q = _random_q(N_IDENTICAL, SEED + 2)
    for q, seed in zip(Q, Q[::-1]):
        target = server.fk(q).pose_stamped[0]
        mine = server.ik(server.ik_request(target, seed, avoid_collisions=False))
        theirs = call_service(ros.executor, kr6, Kr6GetPositionIK.Request(
            pose_stamped=target, seed_state=JointState(name=list(JOINTS), position=list(seed))),
            CALL_TIMEOUT_S)
        assert mine.error_code.val == theirs.error_code.val == MoveItErrorCodes.SUCCESS
        assert list(mine.solution.joint_state.position) == list(theirs.solution.position)


def test_configurations_known_to_collide_are_never_returned(server):
    """Seeded with a colliding configuration, IK with avoid_collisions answers another,
    collision-free one; without, the colliding one itself (so the check is what differs)."""
    checker = SelfCollisionChecker()
    colliding = [np.array(Q_FOLDED)]
    colliding += [q for q in _random_q(400, SEED + 3) if checker.in_collision(q)][:60]
    returned_free = 0
    for q in colliding:
        target = server.fk(q).pose_stamped[0]
        plain = server.ik(server.ik_request(target, q, avoid_collisions=False))
        assert plain.error_code.val == MoveItErrorCodes.SUCCESS
        assert checker.in_collision(np.array(plain.solution.joint_state.position))
        free = server.ik(server.ik_request(target, q))
        if free.error_code.val == MoveItErrorCodes.SUCCESS:
            returned_free += 1
            assert not checker.in_collision(np.array(free.solution.joint_state.position))
        else:
            assert free.error_code.val == MoveItErrorCodes.NO_IK_SOLUTION
            assert "self-collision" in free.error_code.message
    assert returned_free >= 10


def test_every_bad_request_gets_its_error_code(server):
    good = server.fk([0.1, -0.2, 0.3, 0.4, 0.5, 0.6]).pose_stamped[0]

    def ik(**change) -> GetPositionIK.Request:
        req = server.ik_request(copy.deepcopy(good), [0.0] * 6, avoid_collisions=False)
        for key, value in change.items():
            setattr(req.ik_request, key, value)
        return req

    far, world, unnormalised = (copy.deepcopy(good) for _ in range(3))
    far.pose.position.x = 5.0
    world.header.frame_id = "world"
    unnormalised.pose.orientation.w += 0.5
    in_collision = server.ik_request(server.fk(Q_FOLDED).pose_stamped[0], Q_FOLDED)
    in_collision.ik_request.constraints.joint_constraints = [   # only the folded arm
        JointConstraint(joint_name=f"joint_a{j + 1}", position=Q_FOLDED[j],
                        tolerance_above=1e-6, tolerance_below=1e-6) for j in (1, 2)]
    negative_tolerance = ik()
    negative_tolerance.ik_request.constraints.joint_constraints = [
        JointConstraint(joint_name="joint_a1", tolerance_below=-1.0)]
    position_constraint = ik()
    position_constraint.ik_request.constraints.position_constraints = [PositionConstraint()]
    attached = ik(avoid_collisions=True)
    attached.ik_request.robot_state.attached_collision_objects = [
        AttachedCollisionObject(link_name="tool0")]
    unknown_joint = ik()
    unknown_joint.ik_request.robot_state.joint_state.name[2] = "elbow"
    cases = [
        (ik(group_name="arm"), MoveItErrorCodes.INVALID_GROUP_NAME),
        (ik(ik_link_name="link_2"), MoveItErrorCodes.INVALID_LINK_NAME),
        (ik(pose_stamped=world), MoveItErrorCodes.FRAME_TRANSFORM_FAILURE),
        (ik(pose_stamped=far), MoveItErrorCodes.NO_IK_SOLUTION),
        (ik(pose_stamped=unnormalised), MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS),
        (unknown_joint, MoveItErrorCodes.INVALID_ROBOT_STATE),
        (negative_tolerance, MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS),
        (position_constraint, MoveItErrorCodes.INVALID_GOAL_CONSTRAINTS),
        (in_collision, MoveItErrorCodes.NO_IK_SOLUTION),
        (attached, MoveItErrorCodes.COLLISION_CHECKING_UNAVAILABLE),
    ]
    for req, code in cases:
        res = server.ik(req)
        assert res.error_code.val == code, res.error_code.message
        assert res.error_code.message and not res.solution.joint_state.position
    fk_cases = [
        (server.fk(Q_FOLDED, links=()), MoveItErrorCodes.INVALID_LINK_NAME),
        (server.fk(Q_FOLDED, links=("tool0", "gripper")), MoveItErrorCodes.INVALID_LINK_NAME),
        (server.fk(Q_FOLDED, frame="world"), MoveItErrorCodes.FRAME_TRANSFORM_FAILURE),
        (server.fk([0.0] * 5), MoveItErrorCodes.INVALID_ROBOT_STATE),
        (server.fk([math.nan] * 6), MoveItErrorCodes.INVALID_ROBOT_STATE),
    ]
    for res, code in fk_cases:
        assert res.error_code.val == code, res.error_code.message
        assert res.error_code.message
    assert server.fk(Q_FOLDED).error_code.val == MoveItErrorCodes.SUCCESS


def test_the_services_follow_a_namespace_and_a_remap(ros):
    """Relative names: ``__ns`` moves them under the namespace (beside a real
    move_group's), kr6's own too, a remap renames one; the frames are the namespace's
    (``twin/base_link``)."""
    proc = ros.start("kinematics_server", ["-r", "__ns:=/twin", "-r", "compute_fk:=fk"])
    ik = ros.node.create_client(GetPositionIK, "/twin/compute_ik")
    fk = ros.node.create_client(GetPositionFK, "/twin/fk")
    kr6 = ros.node.create_client(Kr6GetPositionIK, "/twin/kr6/compute_ik")
    for client in (ik, fk, kr6):
        ros.wait_for_service(client, proc)
    want = {"/twin/compute_ik", "/twin/fk", "/twin/kr6/compute_fk", "/twin/kr6/compute_ik"}

    def services() -> set[str]:
        """The node's services as the graph has them so far: a node's endpoints come by
        its participant's ``ros_discovery_info``, which may lag the endpoints' own
        discovery (one of them missing while all are matched)."""
        if ("kinematics_server", "/twin") not in ros.node.get_node_names_and_namespaces():
            return set()
        return {name for name, _ in ros.node.get_service_names_and_types_by_node(
            "kinematics_server", "/twin")}
    ros.spin_until(lambda: want <= services(), CALL_TIMEOUT_S)
    served = services()
    assert want <= served
    assert not served & {"/compute_ik", "/compute_fk", "/twin/compute_fk", "/kr6/compute_fk"}
    client = MoveItClient.__new__(MoveItClient)
    client.ros, client.fk_client, client.ik_client = ros, fk, ik
    assert client.fk(Q_FOLDED).error_code.val == MoveItErrorCodes.FRAME_TRANSFORM_FAILURE
    target = client.fk(Q_FOLDED, frame="twin/base_link").pose_stamped[0]
    assert target.header.frame_id == "twin/base_link"
    assert client.ik(client.ik_request(target, Q_FOLDED)).error_code.val == \
        MoveItErrorCodes.SUCCESS
    assert proc.alive(), proc.tail()
