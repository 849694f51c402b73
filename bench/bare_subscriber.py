"""A subscriber that takes every message as raw bytes and drops it: the DDS floor of
receiving a stream, the baseline ``bench_recorder`` compares the recorder to.

``python bare_subscriber.py TOPIC ...`` -- same QoS as the recorder (reliable, depth
``qos.RECORDER_DEPTH``), polled every 50 ms like the recorder's drain thread.
"""

import sys
import time

import rclpy
from sensor_msgs.msg import JointState

from kr6_description.ros.qos import RECORDER

POLL_S = 0.05


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("kr6_bench_bare_subscriber")
    subs = [node.create_subscription(JointState, topic, lambda _msg: None, RECORDER, raw=True)
            for topic in sys.argv[1:]]
    print("subscribed", flush=True)
    try:
        while rclpy.ok():
            time.sleep(POLL_S)
            for sub in subs:
                with sub.handle:
                    while sub.handle.take_message(JointState, True) is not None:
                        pass
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
