"""What one UAV has of each request, and which way each request goes on.

:class:`Custody` owns, under one lock:

- ``held``: each frame this UAV sent, kept until its next hop acknowledges it (``ack``), so that
  a frame whose next hop was lost can be sent again along the request's new route;
- ``progress``: the latest paper layer whose output (0: the image) this UAV has, queued,
  computing, sending or held: what it answers when the coordinator locates a request;
- ``reroutes``: the route of each request rerouted after a UAV was lost (the frame headers
  still carry the route the request began with).

The compute part notes a request's progress, the radio holds what it sends, the UAV handles the
``ack``, ``locate`` and ``reroute`` control messages against it.
"""
from __future__ import annotations

import threading

from devices.queues import Transfer
from splitinfer.core.wire import FrameHeader


class Custody:
    """Frames held for a resend, each request's progress here, and the reroutes."""

    def __init__(self) -> None:
        self.held: dict[tuple[int, int], Transfer] = {}  # (request, layer) -> the frame, until acked
        self.progress: dict[int, int] = {}  # request -> the latest layer whose output this UAV has
        self.reroutes: dict[int, tuple[int, ...]] = {}  # request -> its route after a UAV was lost
        self._lock = threading.Lock()

    def route_of(self, h: FrameHeader) -> tuple[int, ...]:
        return self.reroutes.get(h.request, h.route)

    def hold(self, tr: Transfer) -> None:
        """Keep a frame being sent until its next hop acknowledges it."""
        with self._lock:
            self.held[(tr.header.request, tr.header.layer)] = tr

    def acked(self, request: int, layer: int) -> None:
        """The next hop has the frame: it is no longer held, nor the request's progress here."""
        with self._lock:
            if self.held.pop((request, layer), None) is not None:
                if self.progress.get(request) == layer:
                    del self.progress[request]  # the next hop has it now

    def drop(self, request: int, layer: int) -> None:
        """A held frame that this UAV serves itself now (its next layers became its own)."""
        with self._lock:
            self.held.pop((request, layer), None)

    def note(self, request: int, layer: int) -> None:
        with self._lock:
            if layer >= self.progress.get(request, -1):
                self.progress[request] = layer

    def done(self, request: int) -> None:
        with self._lock:
            self.progress.pop(request, None)

    def locate(self, requests) -> dict[str, int]:
        """The latest layer this UAV has of each of ``requests`` it has any of."""
        with self._lock:
            return {str(r): self.progress[r] for r in requests if r in self.progress}

    def reroute(self, request: int, route: tuple[int, ...]) -> list[tuple[int, Transfer]]:
        """The request goes on along ``route``: the (layer, frame) it holds whose next hop changed."""
        self.reroutes[request] = route
        with self._lock:
            return [(layer, tr) for (r, layer), tr in self.held.items()
                    if r == request and route[layer] != tr.header.dest]

    def held_count(self) -> int:
        with self._lock:
            return len(self.held)

    def clear(self) -> None:
        """Nothing of an earlier run survives (a configure)."""
        with self._lock:
            self.held.clear()
            self.progress.clear()
        self.reroutes.clear()
