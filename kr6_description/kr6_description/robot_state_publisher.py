"""Node ``robot_state_publisher``: the URDF, ``/tf_static`` and ``/tf`` of the KR 6-2.

What ROS's robot_state_publisher does (same parameters, topics and QoS), for the kr6
URDF by default:

* ``/robot_description`` (std_msgs/String, transient local, depth 1): the
  ``robot_description`` parameter, published once;
* ``/tf_static`` (tf2_msgs/TFMessage, transient local): every fixed joint of the URDF
  (link_6 -> flange, flange -> tool0, flange -> each tool of the parameter file),
  published once;
* ``/tf`` (tf2_msgs/TFMessage, reliable, depth 100): one message per ``/joint_states``
  message, stamped with its stamp, a transform per movable joint it names.

The topic names are relative, as upstream's: in a namespace (``-r __ns:=/robot1``) they
are ``/robot1/joint_states`` and ``/robot1/robot_description``; tf stays ``/tf`` and
``/tf_static``, the frames get ``frame_prefix``.

Parameters (read-only): ``robot_description`` (URDF text; default: the one generated
from ``parameter_file`` and ``tool``), ``frame_prefix`` (upstream's meaning, but the
default follows the namespace: ``robot1/`` in ``/robot1``, ``""`` in the root namespace,
as every kr6 node names its frames), kr6's ``world_frame`` and ``base_pose`` (the
robot's place in a cell: ``world_frame -> <prefix>base_link`` on ``/tf_static``, pose
x y z roll pitch yaw in m and rad; ``world_frame`` defaults to ``world`` in a namespace,
to none in the root namespace, so that the un-namespaced stack's frames are upstream's),
``publish_frequency`` (Hz,
upstream's meaning, but default 1000 -- the upstream maximum -- so that every 250 Hz
joint state is published; upstream defaults to 20), ``ignore_timestamp``; QoS overrides
of ``/joint_states`` as upstream (``qos_overrides./joint_states.subscription.*``).
``/joint_states`` is taken as CDR bytes by a thread of its own and ``/tf`` written as
CDR bytes (:mod:`kr6_description.robot_state`); that thread's loop is a C relay on rcl
(:class:`kr6_description.ros.tf_relay.TfRelayThread`): it waits, takes, computes and
publishes every joint state that needs no decision of Python (the name order published
last, due, finite) and hands the others to the Python core. kr6's own parameter ``batch_period`` bounds that
thread's wake-ups (what a node pays most for at 250 Hz): joint states that arrive within
one period are published together, each as its own /tf.

While no subscription matches ``/tf`` (the writer's matched events), the node does not
subscribe to ``/joint_states`` either: ``/tf`` is volatile, so no reader, present or late,
can tell, and a robot holding still with nobody watching costs nothing here (its 250
deliveries a second were 2-3 % of a core on each side: ``./kr6 bench motion``). The first
reader's match subscribes again; its first /tf follows the next joint state that
arrives (a few ms: a new subscription's matching). Unlike upstream, which subscribes
for good, this node is in the graph as a subscriber of ``/joint_states`` only while
``/tf`` has a reader.
"""

from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from kr6_description.model import default_model, load_model
from kr6_description.poses import quaternion_from_rotation, rotation_from_rpy
from kr6_description.robot_state import MAX_PUBLISH_FREQUENCY, RobotStateCore
from kr6_description.ros import names, qos
from kr6_description.ros.frames import declare_frame_prefix
from kr6_description.ros.node_main import run_node
from kr6_description.ros.tf_relay import TfRelayThread
from kr6_description.urdf import robot_urdf


#: Default ``batch_period`` (s): /tf lags /joint_states by at most this; at 250 Hz a
#: wake-up per message costs about 1.6x the CPU of one per 10 ms (2-core host).
BATCH_PERIOD_S = 0.01


class RobotStatePublisher(Node):
    """Publishes the description and static frames, then /tf for every joint state."""

    def __init__(self) -> None:
        super().__init__("robot_state_publisher")

        def declare(name: str, default, description: str, **extra):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, **extra)).value

        parameter_file = declare("parameter_file", "", "Robot parameter file (YAML) of the "
                                 "default robot_description; empty = the shipped KR 6-2 file")
        model = load_model(parameter_file) if parameter_file else default_model()
        tool = declare("tool", model.default_tool, "Tool whose TCP is tool0 in the default "
                       f"robot_description: {', '.join(sorted(model.tools))}")
        urdf = declare("robot_description", robot_urdf(model, tool),
                       "URDF of the robot (default: generated from parameter_file and tool)")
        prefix = declare_frame_prefix(self)
        namespaced = self.get_namespace() != "/"
        world_frame = declare("world_frame", names.WORLD_FRAME if namespaced else "",
                              "Frame that base_link is placed in on /tf_static, not "
                              "prefixed (default: world in a namespace, none in the root "
                              "namespace; empty: none)")
        base_pose = declare("base_pose", [0.0] * 6, "Pose of base_link in world_frame: "
                            "x y z (m) roll pitch yaw (rad, URDF rpy)")
        if len(base_pose) != 6 or not np.isfinite(base_pose).all():
            raise ValueError(f"base_pose must be 6 finite numbers (x y z roll pitch yaw), "
                             f"not {list(base_pose)}")
        x, y, z, *rpy = base_pose
        self.core = RobotStateCore(
            urdf,
            frame_prefix=prefix,
            world_frame=world_frame,
            p_world_root=(x, y, z),
            quat_world_root=tuple(quaternion_from_rotation(rotation_from_rpy(
                np.array(rpy))).tolist()),
            publish_frequency=declare(
                "publish_frequency", MAX_PUBLISH_FREQUENCY,
                "Highest /tf rate per joint (Hz, by joint state stamps)",
                floating_point_range=[FloatingPointRange(
                    from_value=0.0, to_value=MAX_PUBLISH_FREQUENCY, step=0.0)]),
            ignore_timestamp=declare("ignore_timestamp", False,
                                     "Publish every joint state, whatever its stamp"))
        self._description_pub = self.create_publisher(String, names.ROBOT_DESCRIPTION,
                                                      qos.LATCHED)
        self._static_pub = self.create_publisher(TFMessage, names.TF_STATIC, qos.TF_STATIC)
        self._batch_period = declare(
            "batch_period", BATCH_PERIOD_S,
            "At most one wake-up per this period (s): joint states arriving meanwhile "
            "get their /tf together at the next one (0: wake for every message)",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0,
                                                     step=0.0)])
        self._joint_states_topic = self.resolve_topic_name(names.JOINT_STATES)
        self._joint_states: TfRelayThread | None = None
        self._relayed = 0               # by the relays closed so far
        self._subscribed = 0
        self._malformed = 0             # of the subscriptions closed so far
        self._warned_unstamped = False
        self._unheard = 0
        self._tf_pub = self.create_publisher(
            TFMessage, names.TF, qos.TF,
            event_callbacks=PublisherEventCallbacks(matched=self._on_tf_matched))
        self._description_pub.publish(String(data=urdf))
        self._static_pub.publish(self.core.static_message(self.get_clock().now().nanoseconds))
        self._follow_tf_readers()
        placed = f" ({world_frame} -> {prefix}{self.core.root_link})" if world_frame else ""
        self.get_logger().info(
            f"published {self._description_pub.topic_name} ({len(urdf)} bytes) and "
            f"{len(self.core.fixed)} fixed frames{placed} on {names.TF_STATIC}; {names.TF} "
            f"for {len(self.core.movable)} movable joints from {self._joint_states_topic} "
            f"(subscribed while {names.TF} has a reader)")

    def _on_tf_matched(self, _info) -> None:
        self._follow_tf_readers()

    def _follow_tf_readers(self) -> None:
        """Subscribe to /joint_states while /tf has a reader, not otherwise (executor)."""
        wanted = self._tf_pub.get_subscription_count() > 0
        if wanted and self._joint_states is None:
            self._joint_states = TfRelayThread(
                self, self.core, self._tf_pub, names.JOINT_STATES, self._on_joint_state,
                qos.STATE_CONSUMER, name="joint-states",
                qos_overriding_options=QoSOverridingOptions.with_default_policies(),
                min_period_s=self._batch_period)
            self._joint_states.start()
            self._subscribed += 1
        elif not wanted and self._joint_states is not None:
            self._joint_states.close()
            self._malformed += self._joint_states.errors
            self._relayed += self._joint_states.relay.published
            self._joint_states = None

    def _on_joint_state(self, data: bytes) -> None:
        if self._tf_pub.get_subscription_count() == 0:
            # The last /tf reader has just gone (this subscription ends with its event):
            # a volatile writer would deliver this to no one. Not computed.
            self._unheard += 1
            return
        tf = self.core.tf_from_joint_state(data)
        if tf is not None:
            self._tf_pub.publish(tf)
        elif self.core.counts.unstamped == 1 and not self._warned_unstamped:
            self._warned_unstamped = True
            self.get_logger().warning(f"{self._joint_states_topic} without "
                                      f"a stamp are not published (as upstream): set "
                                      f"ignore_timestamp")

    def destroy_node(self) -> None:
        errors, relayed = self._malformed, self._relayed
        if self._joint_states is not None:
            self._joint_states.stop()
            errors += self._joint_states.errors
            relayed += self._joint_states.relay.published
        counts = self.core.counts
        self.get_logger().info(
            f"{counts.published} {names.TF} messages ({relayed} by the C relay); not "
            f"published: {self._unheard} while "
            f"no one subscribed, {counts.throttled} "
            f"throttled, {counts.unstamped} unstamped, {counts.invalid} invalid, "
            f"{counts.no_known_joint} without a known joint, "
            f"{errors} malformed; subscribed to {self._joint_states_topic} "
            f"{self._subscribed} time(s), while {names.TF} had a reader")
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(RobotStatePublisher, args)


if __name__ == "__main__":
    main()
