"""Node ``robot_description_publisher``: the generated URDF on /robot_description.

Publishes once, latched (transient-local, depth 1), so late subscribers get it too.
"""

from __future__ import annotations


from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String

from kr6_description.model import default_model, load_model
from kr6_description.ros.node_main import run_node
from kr6_description.ros import names, qos
from kr6_description.urdf import generate_urdf


class RobotDescriptionPublisher(Node):
    """Declares the parameter file and tool, publishes the URDF built from them."""

    def __init__(self) -> None:
        super().__init__("robot_description_publisher")
        parameter_file = self.declare_parameter(
            "parameter_file", "", ParameterDescriptor(
                description="Robot parameter file (YAML); empty = the shipped KR 6-2 file",
                read_only=True)).value
        model = load_model(parameter_file) if parameter_file else default_model()
        tool = self.declare_parameter(
            "tool", model.default_tool, ParameterDescriptor(
                description=f"Tool mounted on the flange: {', '.join(sorted(model.tools))}",
                read_only=True)).value
        self.urdf = generate_urdf(model, tool)
        self._publisher = self.create_publisher(String, names.ROBOT_DESCRIPTION, qos.LATCHED)
        self._publisher.publish(String(data=self.urdf))
        self.get_logger().info(
            f"published {names.ROBOT_DESCRIPTION} ({len(self.urdf)} bytes, tool '{tool}')")


def main(args: list[str] | None = None) -> None:
    run_node(RobotDescriptionPublisher, args)

if __name__ == "__main__":
    main()
