"""System test: the recorder loses nothing of a topic that appears after it is ready --
a contract topic (subscribed from the recorder's start) and any other topic (subscribed
as soon as discovery shows it) -- once publisher and recorder have matched each other.

Both sides count: a volatile DDS writer sends only to readers it has matched, and a
reader drops what arrives before it knows the writer. The publisher sees its side
(``subscribers_matched``), the recorder logs its own ("TOPIC: N publisher(s) matched").
"""

from __future__ import annotations

import signal

from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from std_msgs.msg import String

from kr6_description.ros import names, qos
from kr6_description.ros.client import wait_for_subscribers

READY_TIMEOUT_S = 20.0
SENT = 50
LATE_TOPIC = "/kr6_test/late"


def _wait_matched(ros, recorder, pub) -> None:
    assert wait_for_subscribers(ros.node, pub, READY_TIMEOUT_S, ros.executor), recorder.tail()
    recorder.wait_for_log(f"{pub.topic_name}: 1 publisher(s) matched",
                          timeout_s=READY_TIMEOUT_S)


def test_every_message_published_after_the_recorder_is_ready_is_in_the_bag(ros, tmp_path):
    bag = tmp_path / "late.mcap"
    recorder = ros.start("kr6_record", args=[str(bag)])
    recorder.wait_for_log("recording to", timeout_s=READY_TIMEOUT_S)
    # a subscriber of the goal poses that is there at once (as motion_server is): the
    # publisher does not wait for the recorder to discover it, only for the subscribers
    # that discovery already shows -- the recorder's among them from its start
    motion_server_like: list[PoseStamped] = []
    ros.node.create_subscription(PoseStamped, names.GOAL_POSE, motion_server_like.append,
                                 qos.COMMAND)
    goal = ros.node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
    _wait_matched(ros, recorder, goal)
    for k in range(SENT):
        msg = PoseStamped()
        msg.header.frame_id = "base_link"
        msg.pose.position.x = float(k)
        goal.publish(msg)
    # a topic outside the contract: subscribed once discovery shows it
    late = ros.node.create_publisher(String, LATE_TOPIC, qos.COMMAND)
    _wait_matched(ros, recorder, late)
    for k in range(SENT):
        late.publish(String(data=str(k)))
    assert ros.spin_until(lambda: len(motion_server_like) == SENT, READY_TIMEOUT_S)
    ros.spin_for(0.5)
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.wait_exit(READY_TIMEOUT_S) == 0, recorder.tail()
    with open(bag, "rb") as stream:
        decoded = [(channel.topic, msg) for _s, channel, _m, msg in make_reader(
            stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert [m.pose.position.x for t, m in decoded if t == names.resolve(names.GOAL_POSE)] == \
        [float(k) for k in range(SENT)]
    assert [m.data for t, m in decoded if t == LATE_TOPIC] == [str(k) for k in range(SENT)]
