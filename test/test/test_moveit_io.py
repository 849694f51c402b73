"""kinematics_server's MoveIt services taken and answered in C (``kr6_kinematics._moveit_io``),
on a node of the test's own on its private domain: for every kind of request (good, odd and
bad, and 200 seeded random IK targets) the C reads the same fields that
``FKQuery.of`` / ``IKQuery.of`` read from the rclpy message, and its response has the same
bytes as the pure-Python path's (``moveit_kinematics.compute_fk`` / ``compute_ik``); a
callback that raises or answers garbage gets the default response sent, and the thread
keeps serving."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped
from moveit_msgs.msg import (AttachedCollisionObject, JointConstraint, OrientationConstraint,
                             PositionConstraint, VisibilityConstraint)
from moveit_msgs.srv import GetPositionFK, GetPositionIK
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from kr6_description.ros.client import call_service
from kr6_description.ros.conversions import pose_from_matrix
from kr6_description.ros.service_thread import ServiceThread
from kr6_kinematics import moveit_kinematics as mk
from kr6_kinematics._moveit_io import serve_fk, serve_ik
from kr6_kinematics.kinematics import Kinematics

SEED = 29
RANDOM_TARGETS = 200
CALL_TIMEOUT_S = 10.0
PREFIX = "robot1/"
BASE = PREFIX + "base_link"
STAMP = (12, 34)
FK_NAME, IK_NAME = "/moveit_io_test/compute_fk", "/moveit_io_test/compute_ik"
Q = [0.3, -0.4, 0.5, 0.6, -0.7, 0.8]
Q_FOLDED = [0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]
NAMES = [f"joint_a{i + 1}" for i in range(6)]
#: The IK services' start time lies this far back (s) for every request: far inside any
#: timeout the requests set, so that the two paths' clocks cannot decide differently.
TIMEOUT_S = 60


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _state(q, names=NAMES) -> JointState:
    return JointState(name=list(names), position=[float(x) for x in q])


def _fk(links, frame=BASE, state=None, multi_dof=()) -> GetPositionFK.Request:
    req = GetPositionFK.Request(fk_link_names=list(links))
    req.header.frame_id = frame
    req.header.stamp = Time(sec=7, nanosec=8)      # ignored: MoveIt stamps now
    req.robot_state.joint_state = _state(Q) if state is None else state
    req.robot_state.multi_dof_joint_state.joint_names = list(multi_dof)
    return req


def _fk_requests() -> list[GetPositionFK.Request]:
    shuffled = [5, 2, 0, 4, 1, 3]
    return [
        _fk(["tool0", "flange", "link_3", "base_link"]),
        _fk(["tool0"], frame="", state=_state([Q[i] for i in shuffled],
                                              [NAMES[i] for i in shuffled])),
        _fk(["tool0", "nope", "link_2", "nix"]),
        _fk([]),
        _fk(["tool0"], frame="wörld"),
        _fk(["tool0"], multi_dof=["virtual_joint"]),
        _fk(["tool0"], state=_state([0.1, math.nan, 0, 0, 0, 0])),
        _fk(["tool0"], state=JointState(position=Q)),
        _fk(["tool0"], state=JointState(position=Q[:5])),
        _fk(["tool0"], state=JointState()),
        _fk(["tool0"], state=_state([0.0, 0, 0, 0, 0, 40.0])),
        _fk(["tool0"], state=_state(Q, ["joint_a1"] * 6)),
    ]


def _ik(kin, q_target=Q, seed=Q, link="", avoid=True, group="manipulator",
        frame=BASE) -> GetPositionIK.Request:
    req = GetPositionIK.Request()
    ik = req.ik_request
    ik.group_name = group
    ik.ik_link_name = link
    ik.avoid_collisions = avoid
    ik.pose_stamped.header.frame_id = frame
    ik.pose_stamped.pose = pose_from_matrix(kin.forward_kinematics(np.array(q_target),
                                                                   link or "tool0"))
    if seed is not None:
        ik.robot_state.joint_state = _state(seed)
    return req


def _ik_requests(kin) -> list[GetPositionIK.Request]:
    out = [_ik(kin), _ik(kin, avoid=False, frame=""), _ik(kin, Q_FOLDED, Q_FOLDED),
           _ik(kin, seed=None), _ik(kin, link="flange"), _ik(kin, group="arm"),
           _ik(kin, link="link_2"), _ik(kin, frame="base_link")]
    far = _ik(kin)
    far.ik_request.pose_stamped.pose.position.x = 3.0
    out.append(far)
    bad = _ik(kin)
    bad.ik_request.pose_stamped.pose.orientation.w = 2.0
    out.append(bad)
    nan = _ik(kin)
    nan.ik_request.pose_stamped.pose.position.y = math.nan
    out.append(nan)
    vector = _ik(kin)
    vector.ik_request.ik_link_name = "ignored"
    flange = _ik(kin, link="flange").ik_request.pose_stamped
    vector.ik_request.pose_stamped_vector = [PoseStamped(header=flange.header,
                                                         pose=flange.pose)]
    vector.ik_request.ik_link_names = ["flange"]
    out.append(vector)
    two = _ik(kin)
    two.ik_request.pose_stamped_vector = [PoseStamped(), PoseStamped()]
    two.ik_request.ik_link_names = ["tool0"]
    out.append(two)
    attached = _ik(kin)
    attached.ik_request.robot_state.attached_collision_objects = [AttachedCollisionObject()]
    out.append(attached)
    multi = _ik(kin)
    multi.ik_request.robot_state.multi_dof_joint_state.joint_names = ["virtual_joint"]
    out.append(multi)
    joint = _ik(kin, Q_FOLDED, Q_FOLDED, avoid=False)
    joint.ik_request.constraints.joint_constraints = [
        JointConstraint(joint_name="joint_a4", position=math.pi, tolerance_above=0.5,
                        tolerance_below=0.5, weight=1.0),
        JointConstraint(joint_name="joint_a1", position=-9.0, tolerance_above=0.1,
                        tolerance_below=0.1)]
    out.append(joint)
    for kind, constraint in (("position_constraints", PositionConstraint()),
                             ("orientation_constraints", OrientationConstraint()),
                             ("visibility_constraints", VisibilityConstraint())):
        req = _ik(kin)
        setattr(req.ik_request.constraints, kind, [constraint])
        out.append(req)
    unknown = _ik(kin)
    unknown.ik_request.constraints.joint_constraints = [JointConstraint(joint_name="jöint")]
    out.append(unknown)
    timed = _ik(kin, Q_FOLDED, Q_FOLDED)
    timed.ik_request.timeout = Duration(sec=TIMEOUT_S // 2, nanosec=999_999_999)
    out.append(timed)
    shuffled = _ik(kin)
    shuffled.ik_request.robot_state.joint_state = _state(Q[::-1], NAMES[::-1])
    out.append(shuffled)
    return out


def _random_ik_requests(kin, rng) -> list[GetPositionIK.Request]:
    model = kin.model
    return [_ik(kin, rng.uniform(model.q_min, model.q_max),
                rng.uniform(model.q_min, model.q_max), avoid=bool(k % 2))
            for k in range(RANDOM_TARGETS)]


class _Recorder:
    """Native services' callbacks that keep the fields the C read."""

    def __init__(self, kin: Kinematics) -> None:
        self.kin = kin
        self.fields: list[object] = []

    def fk(self, *fields) -> mk.FKAnswer:
        self.fields.append(mk.FKQuery(*fields))
        return mk.fk_answer(self.kin, self.fields[-1], STAMP, PREFIX)

    def ik(self, *fields) -> mk.IKAnswer:
        self.fields.append(mk.IKQuery(*fields))
        return mk.ik_answer(self.kin, self.fields[-1], time.monotonic() - TIMEOUT_S / 4,
                            PREFIX)


def _serve(ros, name: str, callbacks):
    server = rclpy.create_node(name, context=ros.context)
    services = ServiceThread(server, name)
    services.create_service(GetPositionFK, FK_NAME, callbacks.fk, native=serve_fk)
    services.create_service(GetPositionIK, IK_NAME, callbacks.ik, native=serve_ik)
    services.start()
    return server, services


def test_the_c_path_reads_and_answers_as_the_python_path_does(ros, kin):
    recorder = _Recorder(kin)
    server, services = _serve(ros, "moveit_io_server", recorder)
    rng = np.random.default_rng(SEED)
    try:
        for srv_type, name, requests, query, compute, arg in (
                (GetPositionFK, FK_NAME, _fk_requests(), mk.FKQuery.of, mk.compute_fk,
                 Time(sec=STAMP[0], nanosec=STAMP[1])),
                (GetPositionIK, IK_NAME,
                 _ik_requests(kin) + _random_ik_requests(kin, rng), mk.IKQuery.of,
                 mk.compute_ik, None)):
            client = ros.node.create_client(srv_type, name)
            codes = set()
            for k, req in enumerate(requests):
                recorder.fields.clear()
                got = call_service(ros.executor, client, req, CALL_TIMEOUT_S)
                assert got is not None, f"{name} request {k}: no answer"
                assert len(recorder.fields) == 1
                assert repr(recorder.fields[0]) == repr(query(req)), f"{name} request {k}"
                start = time.monotonic() - TIMEOUT_S / 4
                expected, _ = compute(kin, req, srv_type.Response(),
                                      arg if arg is not None else start, PREFIX)
                assert serialize_message(got) == serialize_message(expected), (
                    f"{name} request {k}: {got.error_code} != {expected.error_code}")
                codes.add(got.error_code.val)
            assert len(codes) >= 4, codes      # the cases above answer with many codes
    finally:
        services.stop()
        server.destroy_node()


class _Broken:
    """Callbacks that raise, or answer what the C cannot write."""

    def __init__(self) -> None:
        self.calls = 0

    def fk(self, *fields) -> object:
        self.calls += 1
        if self.calls == 1:
            raise RuntimeError("refused on purpose")
        return mk.FKAnswer(val=1, links=["tool0"], poses=[(1.0, 2.0, 3.0)])   # 3 of 7

    def ik(self, *fields) -> object:
        self.calls += 1
        return None if self.calls % 2 else mk.IKAnswer(val=1, q=(0.0,) * 6,
                                                       joint_names=("a", 7))


def test_a_callback_that_raises_or_answers_garbage_gets_the_default_response(ros, kin):
    broken = _Broken()
    server, services = _serve(ros, "moveit_io_broken", broken)
    try:
        fk = ros.node.create_client(GetPositionFK, FK_NAME)
        ik = ros.node.create_client(GetPositionIK, IK_NAME)
        for client, req, srv_type in ((fk, _fk(["tool0"]), GetPositionFK),
                                      (fk, _fk(["tool0"]), GetPositionFK),
                                      (ik, _ik(kin), GetPositionIK),
                                      (ik, _ik(kin), GetPositionIK)):
            got = call_service(ros.executor, client, req, CALL_TIMEOUT_S)
            assert got is not None
            assert serialize_message(got) == serialize_message(srv_type.Response())
        assert broken.calls == 4
        assert services.alive
    finally:
        services.stop()
        server.destroy_node()
