"""A publisher of ``/joint_states``-like messages and nothing else: the floor of sending
sim_robot's stream from a Python process, the baseline ``bench_motion`` compares to.

``python bare_publisher.py TOPIC [--rate HZ]`` -- a ``sensor_msgs/JointState`` of the
six joints (stamp, positions, velocities, efforts) at ``--rate`` (250 Hz, sim_robot's
``publish_rate``), paced by absolute wall time and woken once per message as sim_robot's
physics thread (``wake_period`` 4 ms), with its writer QoS (``qos.STATE_CONSUMER``).
No physics, no controller, no executor work: what is left is a wake-up and a publish.
"""

import argparse
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from kr6_description.ros.conversions import seconds_to_time
from kr6_description.ros.qos import STATE_CONSUMER

JOINTS = [f"joint_a{k}" for k in range(1, 7)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("topic")
    parser.add_argument("--rate", type=float, default=250.0)
    args = parser.parse_args(remove_ros_args()[1:])
    rclpy.init()
    node = rclpy.create_node("kr6_bench_bare_publisher")
    publisher = node.create_publisher(JointState, args.topic, STATE_CONSUMER)
    msg = JointState(name=JOINTS)
    running = threading.Event()
    running.set()

    def publish_loop() -> None:
        period, t0, k = 1.0 / args.rate, time.monotonic(), 0
        state = [0.0] * 12
        while running.is_set():
            k += 1
            lag = time.monotonic() - (t0 + k * period)
            if lag < 0:
                time.sleep(-lag)
            msg.header.stamp = seconds_to_time(time.time())
            msg.position, msg.velocity = state[:6], state[6:]
            msg.effort = state[:6]
            try:
                publisher.publish(msg)
            except Exception:           # noqa: BLE001 -- shutting down mid-publish
                if node.context.ok():
                    raise
                return
    thread = threading.Thread(target=publish_loop, name="publish", daemon=True)
    thread.start()
    print("publishing", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        running.clear()
        thread.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
