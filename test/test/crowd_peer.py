"""Peer process of test_localhost_discovery.py.

``crowd N``: N participants (one rclpy context and node each) that say ``ready`` once all
exist and then idle; ``pub TOPIC``: publishes std_msgs/String on TOPIC every
:data:`PERIOD_S`; ``sub TOPIC``: says ``received`` at its first message, then idles. The
last two say ``ready`` once their endpoint exists.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from std_msgs.msg import String

from kr6_description.ros import qos

PERIOD_S = 0.1


def crowd(count: int) -> None:
    contexts = []
    for k in range(count):
        context = Context()
        rclpy.init(context=context)
        contexts.append((context, rclpy.create_node(f"kr6_test_crowd_{k}", context=context)))
    print("ready", flush=True)
    while True:
        time.sleep(1.0)


def pub_or_sub(role: str, topic: str) -> None:
    rclpy.init()
    node = rclpy.create_node(f"kr6_test_crowd_{role}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if role == "pub":
        publisher = node.create_publisher(String, topic, qos.COMMAND)
        node.create_timer(PERIOD_S, lambda: publisher.publish(String(data=role)))
    else:
        said = []

        def on_message(_msg: String) -> None:
            if not said:
                said.append(True)
                print("received", flush=True)
        node.create_subscription(String, topic, on_message, qos.COMMAND)
    print("ready", flush=True)
    executor.spin()


def main() -> None:
    role = sys.argv[1]
    try:
        if role == "crowd":
            crowd(int(sys.argv[2]))
        else:
            pub_or_sub(role, sys.argv[2])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
