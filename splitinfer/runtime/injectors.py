"""One request injector per clock: when each request's image is sent to its capturing UAV.

Real clock: each request is captured at its arrival offset after the slot starts (in the FIFO
order), and the slot ends when every request completed or failed, or at the slot timeout.
Virtual clock: requests carry modeled capture times, and the coordinator releases the swarm's
stages one at a time in order of readiness (see :meth:`Injectors._inject_virtual`).
One at a time (LoadGen's SingleStream, ``one_at_a_time``): offsets are ignored; each request is
captured as soon as the previous one has ended (on the virtual clock: at its modeled end).
Every record keeps when it was issued, in seconds after its slot started (``issued_s``).

:class:`Injectors` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time

from splitinfer.core.plan import in_fifo_order
from splitinfer.core.wire import encode_msg


class Injectors:
    """The real-clock and the virtual-clock injector."""

    def _inject_real(self, reqs, t: int, one_at_a_time: bool = False) -> None:
        ordered = in_fifo_order(reqs)
        f = self.dilation  # arrivals stretch with every other modeled duration
        longest = max((self.records[r.request_id].predicted_s for r in ordered), default=0.0)
        limit = self._slot_limit_s(longest)
        start = time.monotonic()
        for r in ordered:
            rec = self.records[r.request_id]
            if one_at_a_time:
                self.pump.until(lambda: self.records.ended(q.request_id for q in ordered
                                                            if self.records.was_captured(q.request_id)),
                                 time.monotonic() + limit)
            else:
                target = start + r.offset_s * f
                while (left := target - time.monotonic()) > 0:
                    self.pump.wait(left)
            if rec.status == "pending":
                rec.issued_s = (time.monotonic() - start) / f
                self._capture(rec)
        ids = [r.request_id for r in ordered]
        deadline = time.monotonic() + limit
        self.pump.until(lambda: self.records.ended(ids), deadline)
        for i in ids:
            if self.records[i].status == "pending":
                self.records.fail(self.records[i], f"timeout: no decision within {limit:.1f} s after the slot's last capture")

    def _slot_limit_s(self, longest_s: float) -> float:
        """How long (wall seconds) a slot's requests may take after its last capture: the asked-for
        timeout, or ten seconds plus three times its longest prediction, stretched by F."""
        return self.conf.slot_timeout_s or (10.0 + 3.0 * longest_s * self.dilation)

    def _inject_virtual(self, reqs, one_at_a_time: bool = False) -> None:
        """Modeled time, one stage at a time in the swarm's order of readiness.

        Every request is captured at its offset (modeled seconds from the slot's start; every
        worker's resources are free at 0 when a slot begins), or one at a time at the previous
        one's modeled end. Each worker parks a request's next stage and says when it is ready;
        once every unfinished request has said so, the earliest (ties: capture order) is released,
        runs, and announces the next. That is the order :func:`splitinfer.core.latency.simulate` serves
        in, so modeled figures are the model's.
        """
        ordered = [r for r in in_fifo_order(reqs)
                   if self.records[r.request_id].status == "pending"]
        if not one_at_a_time:
            for r in ordered:
                self._capture_virtual(self.records[r.request_id], r.offset_s)
            self._release_in_order([r.request_id for r in ordered])
            return
        last_end = 0.0
        for r in ordered:
            rec = self.records[r.request_id]
            self._capture_virtual(rec, last_end)
            self._release_in_order([rec.id])
            if rec.status == "completed":
                last_end += rec.measured_s

    def _capture_virtual(self, rec, capture_t: float) -> None:
        rec.issued_s = capture_t
        self._capture(rec, capture_t=capture_t)

    def _release_in_order(self, ids: list[int]) -> None:
        rank = {i: n for n, i in enumerate(ids)}
        limit = self.conf.slot_timeout_s or 60.0
        while True:
            pending = [i for i in ids if self.records[i].status == "pending"]
            if not pending:
                return
            self.pump.until(lambda: all(i in self.ready_stage or self.records[i].status != "pending"
                                         for i in pending), time.monotonic() + limit)
            for i in pending:
                if i not in self.ready_stage and self.records[i].status == "pending":
                    self.records.fail(self.records[i], f"timeout: no stage ready within {limit:.0f} s (virtual clock)")
            waiting = [i for i in pending if i in self.ready_stage and self.records[i].status == "pending"]
            if waiting:
                nxt = min(waiting, key=lambda i: (self.ready_stage[i][0], rank[i]))
                _, uav = self.ready_stage.pop(nxt)
                self.swarm.send(uav, encode_msg("go", run=self.records.run_id, request=nxt))
