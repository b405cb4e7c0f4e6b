"""When each request's image is sent to its capturing UAV: the capture, and one injector per clock.

Wall clock (:class:`WallInjector`): each request is captured at its arrival offset after the
slot starts (in the FIFO order), and the slot ends when every request completed or failed, or
at the slot timeout. Virtual clock (:class:`VirtualInjector`): requests carry modeled capture
times, and the swarm's stages are released one at a time in order of readiness (see
:meth:`VirtualInjector.inject`); it owns the stages the workers said are ready and not yet
released. One at a time (LoadGen's SingleStream, ``one_at_a_time``): offsets are ignored; each
request is captured as soon as the previous one has ended (on the virtual clock: at its modeled
end). Every record keeps when it was issued, in seconds after its slot started (``issued_s``).
:class:`Capture` sends a capture and notes it in the session's records.
"""
from __future__ import annotations

import time

from splitinfer.core.plan import in_fifo_order
from splitinfer.core.messages import encode_msg
from splitinfer.core.wire import tensor_bytes


class Capture:
    """Sends a request's image to its capturing UAV."""

    def __init__(self, swarm, records, assets) -> None:
        self._swarm = swarm
        self._records = records
        self._assets = assets

    def capture(self, rec, capture_t: float | None = None) -> None:
        """Capture ``rec`` now (``capture_t``: its modeled capture time on the virtual clock)."""
        dtype, shape, data = tensor_bytes(self._assets.image(rec.image))
        self._records.captured(rec.id, capture_t)
        self._swarm.send(rec.source, encode_msg("capture", run=self._records.run_id, request=rec.id, route=rec.route,
                                                dtype=dtype, shape=list(shape), capture_t=capture_t), data)

    def again(self, rec) -> None:
        """Capture ``rec`` again (restarted after a loss), at the modeled time it first carried."""
        self.capture(rec, capture_t=self._records.capture_t(rec.id))


class WallInjector:
    """Real time: requests at their offsets (stretched by F), the slot bounded by its timeout."""

    def __init__(self, pump, records, capture: Capture, dilation, slot_timeout_s: float | None) -> None:
        self._pump = pump
        self._records = records
        self._capture = capture
        self._dilation = dilation
        self._slot_timeout_s = slot_timeout_s

    def limit_s(self, longest_s: float) -> float:
        """How long (wall seconds) a slot's requests may take after its last capture: the asked-for
        timeout, or ten seconds plus three times its longest prediction, stretched by F."""
        return self._slot_timeout_s or (10.0 + 3.0 * longest_s * self._dilation.factor)

    def inject(self, reqs, one_at_a_time: bool = False) -> None:
        records = self._records
        ordered = in_fifo_order(reqs)
        f = self._dilation.factor  # arrivals stretch with every other modeled duration
        longest = max((records[r.request_id].predicted_s for r in ordered), default=0.0)
        limit = self.limit_s(longest)
        start = time.monotonic()
        for r in ordered:
            rec = records[r.request_id]
            if one_at_a_time:
                self._pump.until(lambda: records.ended(q.request_id for q in ordered
                                                       if records.was_captured(q.request_id)),
                                 time.monotonic() + limit)
            else:
                target = start + r.offset_s * f
                while (left := target - time.monotonic()) > 0:
                    self._pump.wait(left)
            if rec.status == "pending":
                rec.issued_s = (time.monotonic() - start) / f
                self._capture.capture(rec)
        ids = [r.request_id for r in ordered]
        deadline = time.monotonic() + limit
        self._pump.until(lambda: records.ended(ids), deadline)
        for i in ids:
            if records[i].status == "pending":
                records.fail(records[i], f"timeout: no decision within {limit:.1f} s after the slot's last capture")


class VirtualInjector:
    """Modeled time: captures at modeled times, stages released one at a time."""

    def __init__(self, swarm, pump, records, capture: Capture, slot_timeout_s: float | None) -> None:
        self._swarm = swarm
        self._pump = pump
        self._records = records
        self._capture = capture
        self._slot_timeout_s = slot_timeout_s
        self._ready: dict[int, tuple[float, int]] = {}  # request -> (ready_t, uav) of its parked stage

    def reset(self) -> None:
        """A new session: no stage of an earlier one is waiting."""
        self._ready = {}

    def stage_ready(self, rid: int, ready_t: float, uav: int) -> None:
        """UAV ``uav`` parked request ``rid``'s next stage, ready at modeled time ``ready_t``."""
        rec = self._records.get(rid)
        if rec is not None and rec.status == "pending":
            self._ready[rec.id] = (ready_t, uav)

    def drop(self, uav: int, reason: str = "") -> None:
        """UAV ``uav`` left: a stage parked on it never runs (recovery parks its successor)."""
        for rid in [r for r, (_t, u) in self._ready.items() if u == uav]:
            del self._ready[rid]

    def inject(self, reqs, one_at_a_time: bool = False) -> None:
        """Modeled time, one stage at a time in the swarm's order of readiness.

        Every request is captured at its offset (modeled seconds from the slot's start; every
        worker's resources are free at 0 when a slot begins), or one at a time at the previous
        one's modeled end. Each worker parks a request's next stage and says when it is ready;
        once every unfinished request has said so, the earliest (ties: capture order) is released,
        runs, and announces the next. That is the order :func:`splitinfer.core.latency.simulate` serves
        in, so modeled figures are the model's.
        """
        ordered = [r for r in in_fifo_order(reqs) if self._records[r.request_id].status == "pending"]
        if not one_at_a_time:
            for r in ordered:
                self._capture_at(self._records[r.request_id], r.offset_s)
            self._release_in_order([r.request_id for r in ordered])
            return
        last_end = 0.0
        for r in ordered:
            rec = self._records[r.request_id]
            self._capture_at(rec, last_end)
            self._release_in_order([rec.id])
            if rec.status == "completed":
                last_end += rec.measured_s

    def _capture_at(self, rec, capture_t: float) -> None:
        rec.issued_s = capture_t
        self._capture.capture(rec, capture_t=capture_t)

    def _release_in_order(self, ids: list[int]) -> None:
        records = self._records
        rank = {i: n for n, i in enumerate(ids)}
        limit = self._slot_timeout_s or 60.0
        while True:
            pending = [i for i in ids if records[i].status == "pending"]
            if not pending:
                return
            self._pump.until(lambda: all(i in self._ready or records[i].status != "pending" for i in pending),
                             time.monotonic() + limit)
            ready = self._ready
            for i in pending:
                if i not in ready and records[i].status == "pending":
                    records.fail(records[i], f"timeout: no stage ready within {limit:.0f} s (virtual clock)")
            waiting = [i for i in pending if i in ready and records[i].status == "pending"]
            if waiting:
                nxt = min(waiting, key=lambda i: (ready[i][0], rank[i]))
                _, uav = ready.pop(nxt)
                self._swarm.send(uav, encode_msg("go", run=records.run_id, request=nxt))
