"""A subscriber that takes every message as raw bytes and drops it: the DDS floor of
receiving a stream, the baseline ``bench_recorder`` and ``bench_tf`` compare to.

``python bare_subscriber.py [--threaded | --untaken] [TOPIC ...]`` -- same QoS as the recorder
(reliable, depth ``qos.RECORDER_DEPTH``), polled every 50 ms like the recorder's drain
thread; ``--threaded``: woken by arriving messages, like robot_state_publisher (its
:class:`~kr6_description.ros.subscription_thread.RawSubscriptionThread`, QoS and
``batch_period``); ``--untaken``: subscribed with motion_server's QoS and never taken,
as motion_server's /joint_states while no motion runs (DDS still delivers every message).
"""

import argparse
import time

import rclpy
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from kr6_description.robot_state_publisher import BATCH_PERIOD_S
from kr6_description.ros.qos import RECORDER, STATE_CONSUMER, STATE_POLLED
from kr6_description.ros.subscription_thread import RawSubscriptionThread

POLL_S = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--threaded", action="store_true")
    mode.add_argument("--untaken", action="store_true")
    parser.add_argument("topics", nargs="*", help="none: a bare rclpy node")
    args = parser.parse_args(remove_ros_args()[1:])
    rclpy.init()
    node = rclpy.create_node("kr6_bench_bare_subscriber")
    threads, subs, untaken = [], [], []
    if args.threaded:
        threads = [RawSubscriptionThread(node, JointState, topic, lambda _data: None,
                                         STATE_CONSUMER, min_period_s=BATCH_PERIOD_S)
                   for topic in args.topics]
        for thread in threads:
            thread.start()
    elif args.untaken:
        untaken = [node.create_subscription(JointState, topic, lambda _msg: None,
                                            STATE_POLLED, raw=True) for topic in args.topics]
    else:
        subs = [node.create_subscription(JointState, topic, lambda _msg: None, RECORDER,
                                         raw=True) for topic in args.topics]
    print(f"subscribed ({len(threads or subs or untaken)} topics)", flush=True)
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
        for thread in threads:
            thread.stop()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
