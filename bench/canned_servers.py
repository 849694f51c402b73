"""The same service types as kinematics_server, answering a canned response (computed
once at start, for the benchmark's request): the floor of DDS + rclpy conversion for
exactly those messages, served the way kinematics_server serves (ServiceThread).

Services ``/kr6_bench/fk_canned`` and ``/kr6_bench/ik_canned`` (kr6 types), and
``/kr6_bench/moveit_fk_canned`` and ``/kr6_bench/moveit_ik_canned`` (moveit_msgs types).
"""

import math
import time

from geometry_msgs.msg import PoseStamped
from moveit_msgs.srv import GetPositionFK as MoveItGetPositionFK
from moveit_msgs.srv import GetPositionIK as MoveItGetPositionIK
from rclpy.node import Node
from sensor_msgs.msg import JointState

from kr6_description.ros.node_main import run_node
from kr6_description.ros.service_thread import ServiceThread
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics import moveit_kinematics
from kr6_kinematics.kinematics_requests import compute_fk, compute_ik

FK_SERVICE = "/kr6_bench/fk_canned"
IK_SERVICE = "/kr6_bench/ik_canned"
MOVEIT_FK_SERVICE = "/kr6_bench/moveit_fk_canned"
MOVEIT_IK_SERVICE = "/kr6_bench/moveit_ik_canned"
Q = [0.5, -0.5, math.pi / 6, 0.1, 0.1, 0.1]


def canned_responses() -> tuple[GetPositionFK.Response, GetPositionIK.Response]:
    """The FK and IK answers to the benchmark's requests (bench_kinematics.Q)."""
    kin = Kinematics()
    fk = compute_fk(kin, GetPositionFK.Request(robot_state=JointState(position=Q)),
                    GetPositionFK.Response())
    pose = fk.pose_stamped[0]
    ik = compute_ik(kin, GetPositionIK.Request(
        pose_stamped=PoseStamped(header=pose.header, pose=pose.pose),
        seed_state=JointState(position=Q)), GetPositionIK.Response())
    return fk, ik


def moveit_requests() -> tuple[MoveItGetPositionFK.Request, MoveItGetPositionIK.Request]:
    """The benchmark's /compute_fk and /compute_ik requests, as pymoveit2 sends them
    (all joints named, group ``manipulator``, avoid_collisions on)."""
    kin = Kinematics()
    state = JointState(name=list(kin.model.joint_names), position=Q)
    fk = MoveItGetPositionFK.Request(fk_link_names=[kin.model.tool_frame])
    fk.header.frame_id = kin.model.base_frame
    fk.robot_state.joint_state = state
    pose = canned_responses()[0].pose_stamped[0]
    ik = MoveItGetPositionIK.Request()
    ik.ik_request.group_name = "manipulator"
    ik.ik_request.robot_state.joint_state = state
    ik.ik_request.avoid_collisions = True
    ik.ik_request.pose_stamped = PoseStamped(header=pose.header, pose=pose.pose)
    return fk, ik


def moveit_canned_responses() -> tuple[MoveItGetPositionFK.Response,
                                       MoveItGetPositionIK.Response]:
    """kinematics_server's answers to :func:`moveit_requests`."""
    kin = Kinematics()
    fk_req, ik_req = moveit_requests()
    fk = moveit_kinematics.compute_fk(kin, fk_req, MoveItGetPositionFK.Response(),
                                      fk_req.header.stamp)[0]
    ik = moveit_kinematics.compute_ik(kin, ik_req, MoveItGetPositionIK.Response(),
                                      time.monotonic())[0]
    return fk, ik


class CannedServers(Node):
    """The canned services, answered from a ServiceThread as kinematics_server does."""

    def __init__(self) -> None:
        super().__init__("kr6_bench_canned_servers")
        fk, ik = canned_responses()
        self._service_thread = ServiceThread(self, "canned_services")
        self._service_thread.create_service(GetPositionFK, FK_SERVICE, lambda _q, _r: fk)
        self._service_thread.create_service(GetPositionIK, IK_SERVICE, lambda _q, _r: ik)
        moveit_fk, moveit_ik = moveit_canned_responses()
        self._service_thread.create_service(MoveItGetPositionFK, MOVEIT_FK_SERVICE,
                                            lambda _q, _r: moveit_fk)
        self._service_thread.create_service(MoveItGetPositionIK, MOVEIT_IK_SERVICE,
                                            lambda _q, _r: moveit_ik)
        self._service_thread.start()

    def destroy_node(self) -> None:
        self._service_thread.stop()
        super().destroy_node()


if __name__ == "__main__":
    run_node(CannedServers)
