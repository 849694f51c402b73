"""ros.memory: resident size, and free memory given back after many small objects died."""

from __future__ import annotations

from kr6_description.ros.memory import (IdleRelease, peak_rss_bytes, release_free_memory,
                                        rss_bytes)

MB = 2**20
#: Small objects (above pymalloc's 512 bytes: glibc's heap) making up this much, of which
#: every KEEP-th stays alive: the heap cannot shrink from its top.
GARBAGE_BYTES = 200 * MB
OBJECT_BYTES = 1024
KEEP = 50
#: Freed but kept: at least this share of the garbage, which the trim gives back.
KEPT_SHARE = 0.5
RETURNED_SHARE = 0.5


def test_rss_is_this_process_and_the_peak_bounds_it():
    before = rss_bytes()
    block = bytearray(64 * MB)
    block[::4096] = b"x" * len(block[::4096])      # touch every page
    assert rss_bytes() >= before + 60 * MB
    assert peak_rss_bytes() >= rss_bytes()
    del block


def test_freed_small_objects_stay_resident_until_released():
    release_free_memory()
    idle = rss_bytes()
    garbage = [bytes(OBJECT_BYTES) + bytes([k % 256])
               for k in range(GARBAGE_BYTES // OBJECT_BYTES)]
    kept = garbage[::KEEP]
    del garbage
    freed = rss_bytes()
    assert freed - idle >= KEPT_SHARE * GARBAGE_BYTES, "glibc returned the pages by itself"
    assert release_free_memory()
    assert freed - rss_bytes() >= RETURNED_SHARE * GARBAGE_BYTES
    assert len(kept) == GARBAGE_BYTES // OBJECT_BYTES // KEEP


class _Goal:
    """Stands for an ended action goal, which another library frees later."""


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


WAIT_S = 40.0


def _idle_release() -> tuple[IdleRelease, list[float], _Clock]:
    clock = _Clock()
    released: list[float] = []
    return IdleRelease(WAIT_S, release=lambda: released.append(clock.now), clock=clock), \
        released, clock


def test_nothing_is_released_while_busy_and_a_deferred_release_runs_once_idle():
    memory, released, clock = _idle_release()
    memory.soon()
    for _ in range(5):
        clock.now += 1.0
        assert not memory.poll(busy=True)
    assert released == [] and memory.pending
    assert memory.poll(busy=False)
    assert released == [clock.now] and not memory.pending
    assert not memory.poll(busy=False), "released twice"


def test_a_release_after_an_object_waits_until_it_is_freed():
    memory, released, clock = _idle_release()
    goal = _Goal()
    memory.after(goal)
    clock.now += 1.0
    assert not memory.poll(busy=False) and memory.pending
    del goal
    assert not memory.poll(busy=True), "released while busy"
    assert memory.poll(busy=False)
    assert len(released) == 1 and not memory.pending


def test_a_release_after_an_object_that_lives_on_runs_at_the_deadline():
    memory, released, clock = _idle_release()
    goal = _Goal()
    memory.after(goal)
    clock.now += WAIT_S - 1.0
    assert not memory.poll(busy=False)
    clock.now += 2.0
    assert memory.poll(busy=False) and not memory.pending
    assert goal is not None


def test_soon_releases_now_and_again_once_the_object_is_freed():
    memory, released, clock = _idle_release()
    goal = _Goal()
    memory.soon()
    memory.after(goal)
    assert memory.poll(busy=False), "the plan that died now was not given back"
    assert memory.pending
    del goal
    assert memory.poll(busy=False)
    assert len(released) == 2 and not memory.pending
