"""Node ``dynamics_server``: /kr6/compute_inverse_dynamics (kr6_interfaces/GetInverseDynamics).

Returns the total joint effort and its parts (gravity, Coriolis/centrifugal, friction)
and the mass matrix, from the Pinocchio fast path of :mod:`kr6_dynamics.dynamics`.
A bad request (wrong lengths, NaN/inf, gravity not of length 3) is answered with
INVALID_ROBOT_STATE and a message; the node keeps serving. The service is answered
from a thread of its own (:class:`kr6_description.ros.service_thread.ServiceThread`).
"""

from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from kr6_description.ros.node_main import run_node
from kr6_description.ros import names
from kr6_description.ros.service_thread import ServiceThread
from kr6_description.ros.conversions import (MessageConversionError, vector_from_field,
                                             wrench_to_array)
from kr6_dynamics.dynamics import Dynamics, InvalidDynamicsInputError
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import GetInverseDynamics


def solve(dynamics: Dynamics, request: GetInverseDynamics.Request,
          response: GetInverseDynamics.Response) -> GetInverseDynamics.Response:
    """Fill ``response`` from ``request`` (pure of ROS I/O, so it is testable)."""
    try:
        q = vector_from_field(request.position, "position")
        if len(request.position) == 0:
            raise MessageConversionError("position", "expected 6 values, got 0")
        v = vector_from_field(request.velocity, "velocity")
        a = vector_from_field(request.acceleration, "acceleration")
        gravity = vector_from_field(request.gravity, "gravity", 3,
                                    empty=dynamics.model.gravity)
        wrench = wrench_to_array(request.tool_wrench)
        terms = dynamics.inverse_dynamics_terms(
            q, v, a, gravity=gravity, rotor_inertia=not request.ignore_rotor_inertia,
            friction=not request.ignore_friction,
            tool_wrench=wrench if wrench.any() else None)
    except (MessageConversionError, InvalidDynamicsInputError) as exc:
        response.error_code.val = ErrorCodes.INVALID_ROBOT_STATE
        response.message = str(exc)
        return response
    response.effort = terms.tau.tolist()
    response.gravity_effort = terms.gravity.tolist()
    response.coriolis_effort = terms.coriolis.tolist()
    response.friction_effort = terms.friction.tolist()
    response.mass_matrix = np.asarray(terms.mass_matrix).ravel().tolist()
    response.error_code.val = ErrorCodes.SUCCESS
    response.message = ""
    return response


class DynamicsServer(Node):
    """Thin node: declares the tool, serves inverse dynamics from the core."""

    def __init__(self) -> None:
        super().__init__("dynamics_server")
        tool = self.declare_parameter(
            "tool", "", ParameterDescriptor(
                description="Tool mounted on the flange (tool wrench acts at its TCP); "
                            "empty = the parameter file's default", read_only=True)).value
        self._dynamics = Dynamics(tool=tool or None)
        self._service_thread = ServiceThread(self, "dynamics_services")
        self._service_thread.create_service(GetInverseDynamics, names.COMPUTE_INVERSE_DYNAMICS,
                                            self._serve)
        self._service_thread.start()

    def _serve(self, request: GetInverseDynamics.Request,
               response: GetInverseDynamics.Response) -> GetInverseDynamics.Response:
        try:
            return solve(self._dynamics, request, response)
        except Exception as exc:  # a request must never kill the node
            self.get_logger().error(f"inverse dynamics failed: {exc!r}")
            response.error_code.val = ErrorCodes.FAILURE
            response.message = f"internal error: {exc}"
            return response

    def destroy_node(self) -> None:
        self._service_thread.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(DynamicsServer, args)

if __name__ == "__main__":
    main()
