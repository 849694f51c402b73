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

Parameters (read-only): ``robot_description`` (URDF text; default: the one generated
from ``parameter_file`` and ``tool``), ``frame_prefix``, ``publish_frequency`` (Hz,
upstream's meaning, but default 1000 -- the upstream maximum -- so that every 250 Hz
joint state is published; upstream defaults to 20), ``ignore_timestamp``; QoS overrides
of ``/joint_states`` as upstream (``qos_overrides./joint_states.subscription.*``).
``/joint_states`` is taken as CDR bytes by a thread of its own and ``/tf`` written as
CDR bytes (:mod:`kr6_description.robot_state`); kr6's own parameter ``batch_period``
bounds that thread's wake-ups (what a Python node pays most for at 250 Hz): joint states
that arrive within one period are published together, each as its own /tf.
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from kr6_description.model import default_model, load_model
from kr6_description.robot_state import MAX_PUBLISH_FREQUENCY, RobotStateCore
from kr6_description.ros import names, qos
from kr6_description.ros.node_main import run_node
from kr6_description.ros.subscription_thread import RawSubscriptionThread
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
        self.core = RobotStateCore(
            urdf,
            frame_prefix=declare("frame_prefix", "", "Prefix of every published frame"),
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
        self._tf_pub = self.create_publisher(TFMessage, names.TF, qos.TF)
        self._description_pub.publish(String(data=urdf))
        self._static_pub.publish(self.core.static_message(self.get_clock().now().nanoseconds))
        self._warned_unstamped = False
        self._joint_states = RawSubscriptionThread(
            self, JointState, names.JOINT_STATES, self._on_joint_state, qos.STATE_CONSUMER,
            name="joint-states",
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            min_period_s=declare(
                "batch_period", BATCH_PERIOD_S,
                "At most one wake-up per this period (s): joint states arriving meanwhile "
                "get their /tf together at the next one (0: wake for every message)",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0,
                                                         step=0.0)]))
        self._joint_states.start()
        self.get_logger().info(
            f"published {names.ROBOT_DESCRIPTION} ({len(urdf)} bytes) and "
            f"{len(self.core.fixed)} fixed frames on {names.TF_STATIC}; {names.TF} for "
            f"{len(self.core.movable)} movable joints from {names.JOINT_STATES}")

    def _on_joint_state(self, data: bytes) -> None:
        tf = self.core.tf_from_joint_state(data)
        if tf is not None:
            self._tf_pub.publish(tf)
        elif self.core.counts.unstamped == 1 and not self._warned_unstamped:
            self._warned_unstamped = True
            self.get_logger().warning(f"{names.JOINT_STATES} without a stamp are not "
                                      f"published (as upstream): set ignore_timestamp")

    def destroy_node(self) -> None:
        self._joint_states.stop()
        counts = self.core.counts
        self.get_logger().info(
            f"{counts.published} {names.TF} messages; not published: {counts.throttled} "
            f"throttled, {counts.unstamped} unstamped, {counts.invalid} invalid, "
            f"{counts.no_known_joint} without a known joint, "
            f"{self._joint_states.errors} malformed")
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(RobotStatePublisher, args)


if __name__ == "__main__":
    main()
