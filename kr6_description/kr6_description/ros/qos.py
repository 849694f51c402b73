"""Every QoS profile of the project, in one place."""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from kr6_description.ros import names


def _reliable_volatile(depth: int) -> QoSProfile:
    """Reliable, volatile, keep last ``depth`` (a profile of its own for each use)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: /robot_description (and /tf_static): latched, the last value for late joiners.
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: /tf_static: tf2_ros's StaticBroadcasterQoS (latched, depth 1).
TF_STATIC = LATCHED

#: Readers of /tf_static: tf2_ros's StaticListenerQoS (transient local, depth 100). Every
#: robot_state_publisher of a cell latches its own message on the one topic; a reader of
#: depth 1 keeps only the last that arrived before it took (under load it lost robot1's).
TF_STATIC_LISTENER = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Depth of the streams that must arrive whole at the fast sim's rate (sim_robot's
#: /joint_states writer, robot_state_publisher's reader of it and its /tf writer): 0.75 s
#: of the fast sim's 15,000-27,000 messages a second. A reliable keep-last writer can
#: resend what a starved reader (or a full shared-memory port) lost only while it still
#: holds it: with depth 1000 (40-70 ms of the fast sim) /tf missed 0.4-0.7 % of the fast
#: /joint_states, with 20,000 none (``./kr6 bench tf``). Memory grows only while a reader
#: lags (at most ~7 MB of JointState, ~12 MB of TFMessage per writer).
FAST_STREAM_DEPTH = 20_000

#: /tf: tf2_ros's DynamicBroadcasterQoS (reliable, volatile), but deep instead of 100:
#: /tf comes at the /joint_states rate (250 Hz, or the fast sim's thousands a second),
#: and a reliable keep-last writer drops what a stalled reader has not acknowledged in time.
TF = _reliable_volatile(FAST_STREAM_DEPTH)

#: /joint_states and other state streams (reliable; a late sample is still useful).
STATE = _reliable_volatile(100)

#: Both ends of a state stream that must arrive whole: sim_robot's /joint_states writer
#: and the subscriptions that must see every message (robot_state_publisher: a /tf for
#: each). Deep, so that host stalls and the fast sim's bursts queue whole: a reliable
#: keep-last writer overwrites what a reader has not acknowledged yet (with depth 100,
#: 12 ms of the fast sim's ~8,000 msgs/s, robot_state_publisher missed 2-10 %; with 1000
#: 0.4-0.7 % of 15,000-27,000 msgs/s: :data:`FAST_STREAM_DEPTH`).
STATE_CONSUMER = _reliable_volatile(FAST_STREAM_DEPTH)

#: Command streams to the robot (joint_trajectory_controller/joint_trajectory,
#: /kr6/effort_command, goal poses): the profile of :data:`STATE`.
COMMAND = STATE

#: Command subscriptions of a lock-step sim_robot: every command is a step, so a burst
#: (a replay catching up after a host stall) must queue whole, not overwrite.
LOCKSTEP_COMMAND = _reliable_volatile(1000)

#: Subscriptions of the recorder: deep queues so host stalls of 20-90 ms drop nothing
#: at 1 kHz (the default depth 10 loses 3-10 %).
RECORDER_DEPTH = 1000
RECORDER = _reliable_volatile(RECORDER_DEPTH)

#: /clock of the simulated robot in lock-step mode.
CLOCK = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)

#: /joint_states taken by polling (motion_server drains it every window period while a
#: motion runs): deep enough for 4 s at 250 Hz, so that a host stall loses nothing.
STATE_POLLED = _reliable_volatile(1000)

#: Services (both ends: the server's request queue and response writer, a client's
#: request writer and response queue). The default depth 10 silently drops requests
#: of a burst: one client with 1,000 requests in flight at once must get 1,000 answers
#: (test_service_burst.py), so the queues hold twice that.
SERVICE_DEPTH = 2000
SERVICES = _reliable_volatile(SERVICE_DEPTH)

#: The profile each topic of ``names.TOPIC_TYPES`` is published with, by contract name
#: (in any namespace: ``names.split``); a subscriber that must be in place before the
#: publishers, such as the recorder, subscribes to match.
TOPIC_QOS = {
    names.JOINT_STATES: STATE,
    names.ROBOT_DESCRIPTION: LATCHED,
    names.GOAL_POSE: COMMAND,
    names.EFFORT_COMMAND: COMMAND,
    names.PLANNED_TRAJECTORY: LATCHED,
    names.PLANNED_TOOL_PATH: LATCHED,
    names.TF: TF,
    names.TF_STATIC: TF_STATIC,
    names.CLOCK: CLOCK,
    names.JTC_JOINT_TRAJECTORY: COMMAND,
    names.JTC_CONTROLLER_STATE: STATE,
    names.SIM_STATUS: STATE,
    names.BRIDGE_STATUS: STATE,
}
