"""``./kr6 topics``' discovery wait against a scripted ROS graph (no DDS)."""

from __future__ import annotations

import time
from types import SimpleNamespace

from kr6_bringup_scripts.cli import discover_topics

#: Settle time of these tests (s): short, the graph below is scripted.
SETTLE_S = 0.1
#: When the starved node's latched publisher appears (s after the start).
LATE_PUBLISHER_S = 0.6
#: When a second node's participant is found (s after the start): its first exchange
#: with the client was missed, so it comes with the next announcement.
LATE_PARTICIPANT_S = 0.8
#: The round a list waits for in these tests (s), scaled down like the settle time.
ROUND_S = 1.2
TIMEOUT_S = 3.0


class ScriptedGraph:
    """The graph a client sees of one node that announces its /rosout publisher at
    once and /robot_description only after ``late_s`` (a node starved by a busy host),
    and, after ``participant_s`` if given, of a kinematics_server with /kr6/goal_pose."""

    def __init__(self, late_s: float, participant_s: float | None = None) -> None:
        self.t0 = time.monotonic()
        self.late_s = late_s
        self.participant_s = participant_s

    def _late_participant(self) -> bool:
        return (self.participant_s is not None
                and time.monotonic() - self.t0 >= self.participant_s)

    def get_name(self) -> str:
        return "kr6_cli"

    def get_namespace(self) -> str:
        return "/"

    def get_node_names_and_namespaces(self):
        nodes = [("kr6_cli", "/"), ("robot_state_publisher", "/")]
        return nodes + [("kinematics_server", "/")] if self._late_participant() else nodes

    def _topics(self):
        topics = [("/rosout", ["rcl_interfaces/msg/Log"])]
        if time.monotonic() - self.t0 >= self.late_s:
            topics.append(("/robot_description", ["std_msgs/msg/String"]))
        if self._late_participant():
            topics.append(("/kr6/goal_pose", ["geometry_msgs/msg/PoseStamped"]))
        return topics

    def get_topic_names_and_types(self):
        return self._topics()

    def get_publisher_names_and_types_by_node(self, name, namespace):
        return self._topics()


def _session(graph: ScriptedGraph) -> SimpleNamespace:
    return SimpleNamespace(node=graph, executor=SimpleNamespace(
        spin_once=lambda timeout_sec: time.sleep(timeout_sec)))


def test_echo_waits_for_its_topic_beyond_the_settle_time():
    topics = discover_topics(_session(ScriptedGraph(LATE_PUBLISHER_S)), TIMEOUT_S,
                             settle_s=SETTLE_S, wanted="/robot_description")
    assert "/robot_description" in topics


def test_list_settles_without_waiting_for_a_topic():
    start = time.monotonic()
    topics = discover_topics(_session(ScriptedGraph(LATE_PUBLISHER_S)), TIMEOUT_S,
                             settle_s=SETTLE_S, round_s=SETTLE_S)
    assert "/rosout" in topics and time.monotonic() - start < LATE_PUBLISHER_S


def test_list_waits_a_round_for_a_participant_found_late():
    graph = ScriptedGraph(0.0, participant_s=LATE_PARTICIPANT_S)
    start = time.monotonic()
    topics = discover_topics(_session(graph), TIMEOUT_S, settle_s=SETTLE_S,
                             round_s=ROUND_S)
    assert "/kr6/goal_pose" in topics and "/robot_description" in topics
    assert ROUND_S <= time.monotonic() - start < TIMEOUT_S


def test_an_unknown_topic_ends_at_the_timeout():
    start = time.monotonic()
    topics = discover_topics(_session(ScriptedGraph(LATE_PUBLISHER_S)), 1.0,
                             settle_s=SETTLE_S, wanted="/no_such_topic")
    assert "/no_such_topic" not in topics and time.monotonic() - start >= 1.0
