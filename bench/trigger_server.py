"""An empty std_srvs/Trigger service: the DDS round-trip floor the benchmarks compare to."""

import rclpy
from rclpy.node import Node
from std_srvs.srv import Trigger

from kr6_description.ros.node_main import run_node

SERVICE = "/kr6_bench/trigger"


def _answer(_req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
    res.success = True
    return res


def trigger_server() -> Node:
    """A plain rclpy node serving the empty Trigger from its executor."""
    node = rclpy.create_node("kr6_bench_trigger_server")
    node.create_service(Trigger, SERVICE, _answer)
    return node


if __name__ == "__main__":
    run_node(trigger_server)
