"""One request injector per clock: when each request's image is sent to its capturing UAV.

Real clock: each request is captured at its arrival offset after the slot starts (in the FIFO
order), and the slot ends when every request completed or failed, or at the slot timeout.
Virtual clock: requests are injected one after another in capture order and carry modeled
capture times; the next waits for the previous to end.
One at a time (LoadGen's SingleStream, ``one_at_a_time``): offsets are ignored; each request is
captured as soon as the previous one has ended (on the virtual clock: at its modeled end).
Every record keeps when it was issued, in seconds after its slot started (``issued_s``).

:class:`Injectors` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time


class Injectors:
    """The real-clock and the virtual-clock injector."""

    def _inject_real(self, reqs, t: int, one_at_a_time: bool = False) -> None:
        ordered = sorted(reqs, key=lambda r: (r.offset_s, r.request_id))
        longest = max((self.records[r.request_id].predicted_s for r in ordered), default=0.0)
        limit = self.conf.slot_timeout_s or (10.0 + 3.0 * longest)
        start = time.monotonic()
        for r in ordered:
            rec = self.records[r.request_id]
            if one_at_a_time:
                self._pump_until(lambda: all(self.records[q.request_id].status != "pending" for q in ordered
                                             if q.request_id in self.injected_at), time.monotonic() + limit)
            else:
                target = start + r.offset_s
                while (left := target - time.monotonic()) > 0:
                    self._pump(left)
            if rec.status == "pending":
                rec.issued_s = time.monotonic() - start
                self._capture(rec)
        ids = [r.request_id for r in ordered]
        deadline = time.monotonic() + limit
        self._pump_until(lambda: all(self.records[i].status != "pending" for i in ids), deadline)
        for i in ids:
            if self.records[i].status == "pending":
                self._fail(self.records[i], f"timeout: no decision within {limit:.1f} s after the slot's last capture")

    def _inject_virtual(self, reqs, slot_start: float, one_at_a_time: bool = False) -> float:
        """Modeled time: each request captured at slot start + offset (or at the previous one's
        end, one at a time), one after another."""
        end = slot_start + self.s.slot_s
        last_end = slot_start
        for r in sorted(reqs, key=lambda r: (r.offset_s, r.request_id)):
            rec = self.records[r.request_id]
            if rec.status != "pending":
                continue
            capture_t = last_end if one_at_a_time else slot_start + r.offset_s
            rec.issued_s = capture_t - slot_start
            self._capture(rec, capture_t=capture_t)
            limit = self.conf.slot_timeout_s or 60.0
            self._pump_until(lambda: rec.status != "pending", time.monotonic() + limit)
            if rec.status == "pending":
                self._fail(rec, f"timeout: no decision within {limit:.0f} s (virtual clock)")
            elif rec.status == "completed":
                last_end = capture_t + rec.measured_s
                end = max(end, last_end)
        return end
