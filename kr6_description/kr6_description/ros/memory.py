"""Memory of long-running nodes: their resident size, and giving freed memory back.

CPython frees a large message's millions of small objects into glibc's heap, which keeps
the pages (the freed chunks lie between live ones, so the heap's top cannot shrink):
after a 5,000-segment program motion_server stayed 113 MB above its idle size, most of
it free memory (``bench/bench_memory.py``). ``malloc_trim(0)`` returns every free page
of the heap to the system (glibc >= 2.8; elsewhere :func:`release_free_memory` does
nothing).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import os
import time
import weakref
from typing import Callable

PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def rss_bytes(pid: int | None = None) -> int:
    """Resident set size of a process (this one by default), bytes."""
    with open(f"/proc/{pid or 'self'}/statm", encoding="ascii") as statm:
        return int(statm.read().split()[1]) * PAGE_BYTES


def peak_rss_bytes(pid: int | None = None) -> int:
    """The largest resident set size a process has had (VmHWM), bytes."""
    with open(f"/proc/{pid or 'self'}/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise OSError("no VmHWM in /proc/.../status")


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    """glibc's ``malloc_trim``, or None where there is none (looked up once)."""
    name = ctypes.util.find_library("c")
    try:
        trim = ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None
    if trim is not None:
        trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_free_memory() -> bool:
    """Collect garbage, then give the heap's free pages back (``malloc_trim(0)``).

    Takes a few milliseconds (call it when a large object died, not per message);
    True if memory was returned to the system.
    """
    gc.collect()
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False


class IdleRelease:
    """When to give freed memory back: soon after it died, never while the node is busy.

    :func:`release_free_memory` takes tens of ms on a large heap (gc and
    ``malloc_trim``): run mid-motion it made a streamed window late (a clean-clone CI
    failure, 10 mm off the path). ``soon()`` asks for a release (a plan died now);
    ``after(obj)`` for one once ``obj`` is gone, which another library frees later (an
    ended action goal, its request, is dropped by rclpy ``result_timeout`` after its end),
    waiting at most ``wait_s`` (monotonic s). ``poll(busy)`` releases what is due, only
    when ``busy`` is False.
    """

    def __init__(self, wait_s: float,
                 release: Callable[[], object] = release_free_memory,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._wait_s = wait_s
        self._release = release
        self._clock = clock
        self._soon = False
        self._refs: list[weakref.ref] = []
        self._deadline = 0.0

    @property
    def pending(self) -> bool:
        """A release is still to come."""
        return self._soon or bool(self._refs)

    def soon(self) -> None:
        """Release at the next poll while not busy."""
        self._soon = True

    def after(self, obj: object) -> None:
        """Release once ``obj`` has been freed (or ``wait_s`` from now at the latest)."""
        self._refs.append(weakref.ref(obj))
        self._deadline = self._clock() + self._wait_s

    def poll(self, busy: bool) -> bool:
        """Release now if one is due and not ``busy``; True if it released."""
        if busy:
            return False
        due = self._soon
        if self._refs:
            alive = [ref for ref in self._refs if ref() is not None]
            if alive and self._clock() < self._deadline:
                self._refs = alive
            else:
                self._refs = []
                due = True
        if not due:
            return False
        self._soon = False
        self._release()
        return True
