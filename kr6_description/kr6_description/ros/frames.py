"""The tf frames of a node's stack: their prefix follows the node's namespace.

A stack in ``/robot1`` names its frames ``robot1/base_link`` ... ``robot1/tool0``
(robot_state_publisher's ``frame_prefix``); the other nodes name the same frames in the
messages they send and check (FK results, goal poses, planned paths), so every node
declares the same read-only ``frame_prefix`` with the same default.
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from kr6_description.ros import names


def declare_frame_prefix(node: Node) -> str:
    """Declare the read-only parameter ``frame_prefix`` of ``node`` and return it:
    the prefix of every tf frame the node names; default from the namespace
    (``/robot1`` -> ``robot1/``, ``""`` in the root namespace)."""
    return node.declare_parameter(
        "frame_prefix", names.frame_prefix(node.get_namespace()), ParameterDescriptor(
            description="Prefix of every tf frame this node names (default: the node's "
                        "namespace and a slash, '' in the root namespace)",
            read_only=True)).value
