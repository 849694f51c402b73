"""``./kr6 topics``' discovery wait against a scripted ROS graph (no DDS)."""

from __future__ import annotations

import time
from types import SimpleNamespace

from kr6_bringup_scripts.cli import discover_topics

#: Settle time of these tests (s): short, the graph below is scripted.
SETTLE_S = 0.1
#: When the starved node's latched publisher appears (s after the start).
LATE_PUBLISHER_S = 0.6
TIMEOUT_S = 3.0


class ScriptedGraph:
    """The graph a client sees of one node that announces its /rosout publisher at
    once and /robot_description only after ``late_s`` (a node starved by a busy host)."""

    def __init__(self, late_s: float) -> None:
        self.t0 = time.monotonic()
        self.late_s = late_s

    def get_name(self) -> str:
        return "kr6_cli"

    def get_namespace(self) -> str:
        return "/"

    def get_node_names_and_namespaces(self):
        return [("kr6_cli", "/"), ("robot_state_publisher", "/")]

    def _topics(self):
        topics = [("/rosout", ["rcl_interfaces/msg/Log"])]
        if time.monotonic() - self.t0 >= self.late_s:
            topics.append(("/robot_description", ["std_msgs/msg/String"]))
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
                             settle_s=SETTLE_S)
    assert "/rosout" in topics and time.monotonic() - start < LATE_PUBLISHER_S


def test_an_unknown_topic_ends_at_the_timeout():
    start = time.monotonic()
    topics = discover_topics(_session(ScriptedGraph(LATE_PUBLISHER_S)), 1.0,
                             settle_s=SETTLE_S, wanted="/no_such_topic")
    assert "/no_such_topic" not in topics and time.monotonic() - start >= 1.0
