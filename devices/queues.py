"""What waits on a UAV and in what order: the ready queue and the items it carries.

A :class:`ReadyQueue` serves items in order of readiness (ties: arrival order), like the FIFO
of the discrete-event model in :mod:`splitinfer.core.latency`. The compute thread's queue carries
:class:`Job` items (and untimed :class:`Task` warm-ups), the radio thread's :class:`Transfer`.
"""
from __future__ import annotations

import heapq
import itertools
import threading
from dataclasses import dataclass, field
from typing import Any, Callable

from splitinfer.core.wire import FrameHeader


@dataclass(order=True)
class _Queued:
    ready_t: float
    seq: int
    item: Any = field(compare=False)


@dataclass
class Task:
    """Untimed work for the compute thread itself (warm-up), not a request's job."""

    fn: Callable[[], None]
    done: threading.Event

    def run(self) -> None:
        try:
            self.fn()
        finally:
            self.done.set()


class ReadyQueue:
    """A blocking queue served in order of readiness (ties: arrival order), like the model's FIFO."""

    def __init__(self) -> None:
        self._heap: list[_Queued] = []
        self._cond = threading.Condition()
        self._seq = itertools.count()
        self._closed = False

    def put(self, ready_t: float, item: Any) -> None:
        with self._cond:
            heapq.heappush(self._heap, _Queued(ready_t, next(self._seq), item))
            self._cond.notify()

    def get(self) -> Any:
        """The next item, or None once closed."""
        with self._cond:
            while not self._heap and not self._closed:
                self._cond.wait()
            if self._closed:
                return None
            return heapq.heappop(self._heap).item

    def __len__(self) -> int:
        with self._cond:
            return len(self._heap)

    def clear(self) -> int:
        """Drop everything waiting (a reset between sessions); returns how many items were dropped."""
        with self._cond:
            n = len(self._heap)
            self._heap.clear()
            return n

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass
class Job:
    """A request's activation waiting for this UAV's compute, from paper layer ``first``."""

    header: FrameHeader  # of the frame that brought it (or the capture)
    data: bytes | bytearray
    first: int
    ready_t: float
    hops: list
    ack: bool = False  # it came from another UAV, which holds a copy until this one acknowledges it


@dataclass
class Transfer:
    header: FrameHeader  # what the receiver will read (layer, dtype, shape, route ...)
    data: bytes
    ready_t: float
    hops: list
