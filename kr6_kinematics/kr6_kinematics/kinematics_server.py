"""Node ``kinematics_server``: /kr6/compute_fk and /kr6/compute_ik, and MoveIt's
/compute_fk and /compute_ik (moveit_msgs types, move_group's semantics).

Every name is relative: in a namespace (``-r __ns:=/robot1``) the services are
``/robot1/kr6/compute_fk`` ... ``/robot1/compute_ik``, and the poses are in the
namespace's frame ``robot1/base_link`` (parameter ``frame_prefix``).

Thin glue over :class:`kr6_kinematics.kinematics.Kinematics`: the request handling is in
:mod:`kr6_kinematics.kinematics_requests` (kr6 types) and
:mod:`kr6_kinematics.moveit_kinematics` (moveit_msgs types); every bad request gets an
error code and a message, and the node keeps serving. The MoveIt services have relative
names (``compute_fk``, ``compute_ik``) so that a namespace or a remap moves them, e.g.
next to a real move_group.

All four services are answered from a thread of their own
(:class:`kr6_description.ros.service_thread.ServiceThread`: no executor round per
request); parameters stay with the executor. The MoveIt requests are taken and
answered in C (:mod:`kr6_kinematics._moveit_io`: rclpy's conversion of those nested
messages was most of a round trip), the answer computed by
:mod:`kr6_kinematics.moveit_kinematics` from the fields it reads.
"""

from __future__ import annotations

import time

from moveit_msgs.srv import GetPositionFK as MoveItGetPositionFK
from moveit_msgs.srv import GetPositionIK as MoveItGetPositionIK
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from kr6_description.ros import names
from kr6_description.ros.frames import declare_frame_prefix
from kr6_description.ros.node_main import run_node
from kr6_description.ros.service_thread import ServiceThread
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from kr6_kinematics._moveit_io import serve_fk, serve_ik
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.kinematics_requests import RequestError, compute_fk, compute_ik
from kr6_kinematics.moveit_kinematics import (FKAnswer, FKQuery, IKAnswer, IKQuery, fk_answer,
                                              ik_answer)


class KinematicsServer(Node):
    """Declares the tool, serves FK and IK from the core, with kr6's and MoveIt's types."""

    def __init__(self) -> None:
        super().__init__("kinematics_server")
        tool = self.declare_parameter(
            "tool", "", ParameterDescriptor(
                description="Tool mounted on the flange (defines tool0); empty = the "
                            "parameter file's default", read_only=True)).value
        self._kin = Kinematics(tool=tool or None)
        self._frame_prefix = declare_frame_prefix(self)
        checker = self._kin.collision_checker  # built now, not by the first request
        self._service_thread = ServiceThread(self, "kinematics_services")
        kr6_fk = self._service_thread.create_service(GetPositionFK, names.COMPUTE_FK, self._fk)
        kr6_ik = self._service_thread.create_service(GetPositionIK, names.COMPUTE_IK, self._ik)
        fk = self._service_thread.create_service(MoveItGetPositionFK, names.MOVEIT_COMPUTE_FK,
                                                 self._moveit_fk, native=serve_fk)
        ik = self._service_thread.create_service(MoveItGetPositionIK, names.MOVEIT_COMPUTE_IK,
                                                 self._moveit_ik, native=serve_ik)
        self._service_thread.start()
        self.get_logger().info(f"serving {kr6_fk.srv_name}, {kr6_ik.srv_name}, "
                               f"{fk.srv_name} and {ik.srv_name} (tool '{self._kin.tool.name}'; "
                               f"frames '{self._frame_prefix}{self._kin.model.base_frame}'; "
                               f"self-collision: {len(checker.pairs)} pairs of cylinders)")

    def _answer(self, handler, req, res):
        try:
            handler(self._kin, req, res, self._frame_prefix)
            res.error_code.val = ErrorCodes.SUCCESS
            res.message = ""
        except RequestError as exc:
            res.error_code.val = exc.code
            res.message = str(exc)
        except Exception as exc:  # a request must never kill the node
            self.get_logger().error(f"request failed: {exc!r}")
            res.error_code.val = ErrorCodes.FAILURE
            res.message = f"internal error: {exc}"
        return res

    def _fk(self, req: GetPositionFK.Request, res: GetPositionFK.Response):
        return self._answer(compute_fk, req, res)

    def _ik(self, req: GetPositionIK.Request, res: GetPositionIK.Response):
        return self._answer(compute_ik, req, res)

    def _moveit_fk(self, *fields) -> FKAnswer:
        """The answer to the fields of a request, as _moveit_io.serve_fk reads them."""
        answer = fk_answer(self._kin, FKQuery(*fields),
                           self.get_clock().now().seconds_nanoseconds(), self._frame_prefix)
        if answer.message:
            self.get_logger().warning(f"compute_fk: error {answer.val}: {answer.message}")
        return answer

    def _moveit_ik(self, *fields) -> IKAnswer:
        """The answer to the fields of a request, as _moveit_io.serve_ik reads them."""
        answer = ik_answer(self._kin, IKQuery(*fields), time.monotonic(), self._frame_prefix)
        if answer.message:
            self.get_logger().warning(f"compute_ik: error {answer.val}: {answer.message}")
        return answer

    def destroy_node(self) -> None:
        self._service_thread.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(KinematicsServer, args)


if __name__ == "__main__":
    main()
