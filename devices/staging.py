"""Where a request's next stage waits on one UAV before it is served.

:class:`Staging` owns the UAV's two ready-ordered queues (:class:`~devices.queues.ReadyQueue`):
``compute``, which the compute thread serves (:mod:`devices.compute`), and ``radio``, which the
radio thread serves (:mod:`devices.radio`); and, under the virtual clock, the stages *parked*
until the coordinator releases them. Every part hands a request's stage on through
:meth:`Staging.to_compute` or :meth:`Staging.to_radio`, never to a queue directly.

Nothing is slept under the virtual clock, so a worker cannot tell whether a stage with an
earlier modeled time is still on its way from another UAV; so a ready stage is parked and
announced (a ``ready`` message), and the coordinator, which hears of every ready stage, releases
them one at a time (``go``, :meth:`Staging.release`) in the swarm's order of readiness (ties:
capture order), the order :func:`splitinfer.core.latency.simulate` serves in.
"""
from __future__ import annotations

import threading
from typing import Callable

from devices.queues import Job, ReadyQueue, Transfer
from splitinfer.core.messages import encode_msg
from splitinfer.core.wire import WireError


class Staging:
    """A UAV's compute and radio queues, and the stages parked under the virtual clock."""

    def __init__(self, uav_id: int, send_up: Callable[[bytes], None]) -> None:
        self.uav_id = uav_id
        self.send_up = send_up  # where a parked stage is announced
        self.compute = ReadyQueue()  # Job items (and untimed warm-up Tasks)
        self.radio = ReadyQueue()  # Transfer items
        self.parked: dict[int, tuple[ReadyQueue, float, Job | Transfer]] = {}  # request -> its next stage
        self._lock = threading.Lock()
        self.clock = None  # set by the UAV with every part's

    def to_compute(self, job: Job) -> None:
        self._stage(self.compute, job)

    def to_radio(self, transfer: Transfer) -> None:
        self._stage(self.radio, transfer)

    def _stage(self, q: ReadyQueue, item: Job | Transfer) -> None:
        """``item``, ready at its ``ready_t``: queued at once, or, under the virtual clock, parked
        until the coordinator releases it."""
        ready_t = item.ready_t
        if not self.clock.virtual:
            q.put(ready_t, item)
            return
        rid = item.header.request
        with self._lock:
            self.parked[rid] = (q, ready_t, item)
        self.send_up(encode_msg("ready", run=item.header.run, request=rid, uav=self.uav_id, ready_t=ready_t))

    def release(self, request: int) -> None:
        """The coordinator's ``go``: the request's parked stage joins its queue."""
        with self._lock:
            parked = self.parked.pop(request, None)
        if parked is None:
            raise WireError(f"UAV {self.uav_id} holds no stage of request {request}")
        q, ready_t, item = parked
        q.put(ready_t, item)

    def clear(self) -> None:
        """Drop every waiting stage (a reset between sessions)."""
        self.compute.clear()
        with self._lock:
            self.parked.clear()
        self.radio.clear()

    def close(self) -> None:
        """Release both threads: their queues answer None from now on."""
        self.compute.close()
        self.radio.close()
