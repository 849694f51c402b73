"""System test: a closed ClientSession leaves no node in the graph, also when it held an
action client (rclpy's destroy_node leaves those, and each keeps the node alive)."""

from __future__ import annotations

from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionClient

from kr6_bringup_scripts.domain import lease_domain
from kr6_description.ros import names
from kr6_description.ros.client import ClientSession

DISCOVERY_TIMEOUT_S = 15.0
CLOSING = "kr6_closing_client"


def test_a_closed_session_with_an_action_client_leaves_the_graph():
    with lease_domain() as lease:
        probe = ClientSession("kr6_probe", domain_id=lease.domain_id)
        try:
            def seen() -> bool:
                return CLOSING in probe.node.get_node_names()
            session = ClientSession(CLOSING, domain_id=lease.domain_id)
            action = ActionClient(session.node, FollowJointTrajectory,
                                  names.JTC_FOLLOW_JOINT_TRAJECTORY)
            assert probe.spin_until(seen, DISCOVERY_TIMEOUT_S), "the probe sees the node"
            session.close()
            assert probe.spin_until(lambda: not seen(), DISCOVERY_TIMEOUT_S), \
                "the closed session's node is still in the graph"
            del action
        finally:
            probe.close()
