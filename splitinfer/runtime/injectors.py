"""One request injector per clock: when each request's image is sent to its capturing UAV.

Real clock: each request is captured at its arrival offset after the slot starts (in the FIFO
order), and the slot ends when every request completed or failed, or at the slot timeout.
Virtual clock: requests are injected one after another in capture order and carry modeled
capture times; the next waits for the previous to end.

:class:`Injectors` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time


class Injectors:
    """The real-clock and the virtual-clock injector."""

    def _inject_real(self, reqs, t: int) -> None:
        ordered = sorted(reqs, key=lambda r: (r.offset_s, r.request_id))
        start = time.monotonic()
        for r in ordered:
            target = start + r.offset_s
            while (left := target - time.monotonic()) > 0:
                self._pump(left)
            if self.records[r.request_id].status == "pending":
                self._capture(self.records[r.request_id])
        ids = [r.request_id for r in ordered]
        longest = max((self.records[i].predicted_s for i in ids), default=0.0)
        limit = self.conf.slot_timeout_s or (10.0 + 3.0 * longest)
        deadline = time.monotonic() + limit
        self._pump_until(lambda: all(self.records[i].status != "pending" for i in ids), deadline)
        for i in ids:
            if self.records[i].status == "pending":
                self._fail(self.records[i], f"timeout: no decision within {limit:.1f} s after the slot's last capture")

    def _inject_virtual(self, reqs, slot_start: float) -> float:
        """Modeled time: each request captured at slot start + offset, one after another."""
        end = slot_start + self.s.slot_s
        for r in sorted(reqs, key=lambda r: (r.offset_s, r.request_id)):
            rec = self.records[r.request_id]
            if rec.status != "pending":
                continue
            self._capture(rec, capture_t=slot_start + r.offset_s)
            limit = self.conf.slot_timeout_s or 60.0
            self._pump_until(lambda: rec.status != "pending", time.monotonic() + limit)
            if rec.status == "pending":
                self._fail(rec, f"timeout: no decision within {limit:.0f} s (virtual clock)")
            elif rec.status == "completed":
                end = max(end, slot_start + r.offset_s + rec.measured_s)
        return end
