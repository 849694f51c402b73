"""motion_server gives freed memory back between motions only (a release mid-motion made
a streamed window late: gc and malloc_trim take tens of ms on a large heap), and from its
poll timer, not in the callback that ended a motion (the goal's result would wait)."""

from __future__ import annotations

from types import SimpleNamespace

from kr6_description.ros.memory import IdleRelease
from kr6_kinematics.motion_server import DROPPED_WAIT_S, MotionServer


class _Timer:
    """The part of an rclpy timer motion_server uses for its memory poll."""

    def __init__(self) -> None:
        self.canceled = True

    def cancel(self) -> None:
        self.canceled = True

    def reset(self) -> None:
        self.canceled = False

    def is_canceled(self) -> bool:
        return self.canceled


class _Goal:
    """Stands for an ended goal handle, which the action server drops later."""


def _server(active: object | None) -> tuple[SimpleNamespace, list[int]]:
    """MotionServer's memory methods on a stand-in node (no rclpy context needed)."""
    released: list[int] = []
    node = SimpleNamespace(_active=active, _memory_timer=_Timer(),
                           _memory=IdleRelease(DROPPED_WAIT_S,
                                               release=lambda: released.append(1)))
    node._poll_memory = lambda: MotionServer._poll_memory(node)
    return node, released


def test_a_goal_preempted_by_a_goal_pose_is_released_after_that_motion_ends():
    node, released = _server(active=object())          # the goal pose's motion streams
    goal = _Goal()
    MotionServer._release_memory(node)                  # the preempted goal's plan died
    MotionServer._release_memory(node, after=goal)      # and its goal ended
    for _ in range(3):                                  # the timer polls mid-motion
        node._poll_memory()
    assert released == [], "memory released while a motion streams"
    assert not node._memory_timer.canceled, "no poll left for after the motion"
    node._active = None                                 # the goal pose's motion ended
    node._poll_memory()
    assert released == [1]
    del goal                                            # the action server drops it
    node._poll_memory()
    assert released == [1, 1] and node._memory_timer.canceled


def test_between_motions_a_dead_plan_is_released_at_the_next_poll_not_by_the_caller():
    node, released = _server(active=None)
    MotionServer._release_memory(node)                  # a goal's result waits for this
    assert released == [], "released in the callback that ended the motion"
    assert not node._memory_timer.canceled, "no poll to release it"
    node._poll_memory()
    assert released == [1] and node._memory_timer.canceled
