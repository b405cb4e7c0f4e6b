"""A UAV's radio: transfers paced at the channel's rate, and frames reassembled on arrival.

One radio thread serves transfers in order of readiness; a transfer of K bytes takes 8 K / rho
seconds, rho from :func:`splitinfer.core.channel.rate_table_bps` for the current cells; the bytes
really flow at that rate: the frame goes out in chunks, each released when the emulated radio
has had time to send it. Under ``radio_mode == "tc"`` the kernel shapes each link instead (see
:mod:`splitinfer.runtime.shaping`): the frame goes out at once, and it is ready at the receiver
when it really arrived. Arriving chunks are reassembled per (request, layer, sender) in a
bounded :class:`~splitinfer.core.wire.Inbox` (shapes the net really produces, a few frames, a
timeout) and the whole activation is queued for the compute thread at its modeled arrival.

:class:`Radio` is a part of :class:`devices.uav.Uav`: it uses the UAV's ``_radio`` and ``_cpu``
queues, ``_tx_lock``, ``_tx_free``, ``rates``, ``held``, ``inbox``, ``run``, ``clock``, ``counters``,
``rejections``, ``transport``, ``radio_mode`` and ``_fail``.
"""
from __future__ import annotations

import time
import traceback

from devices.queues import Job, Transfer
from splitinfer.core.channel import transfer_s
from splitinfer.core.wire import FrameHeader, WireError, chunk_bounds

#: A frame goes out in chunks that each take about this long on the emulated radio ...
CHUNK_AIRTIME_S = 0.004
#: ... but no smaller or larger than these (per-put overhead vs. pacing granularity).
MIN_CHUNK, MAX_CHUNK = 2048, 65536
#: A transfer whose last chunk is ready to leave later than this past its modeled end is late.
LATE_TOLERANCE_S = 0.0005


class Radio:
    """The radio thread's work (paced sending) and the receiving side (reassembly)."""

    def on_chunk(self, attachment: bytes, payload: bytes, sender: int | None = None) -> None:
        """One chunk (already unsealed: ``sender`` is who sealed it); nothing it holds can do
        more than fail its request."""
        try:
            header = FrameHeader.from_bytes(attachment)
        except WireError as exc:
            self._reject("frame-header", f"rejected frame: {exc}")
            return
        if header.run != self.run or header.dest != self.uav_id or self.inbox is None:
            self.counters.stale_frames += 1
            self._reject("frame-stale")
            return
        if sender is not None and header.sender != sender:
            self._reject("frame-sender", f"frame claims sender {header.sender}, sealed by {sender}")
            return
        self.counters.bytes_received += len(payload)
        try:
            asm = self.inbox.add(header, payload)
        except WireError as exc:
            self._reject("frame-bounds", f"rejected frame: {exc}")
            self._fail(header, f"UAV {self.uav_id} rejected a frame: {exc}")
            return
        done = asm is not None
        if not done:
            return
        self.counters.frames_received += 1
        last = asm.header
        self._note(last.request, last.layer)
        clock = self.clock
        # a kernel-shaped link delivers at the shaped time itself: the frame is ready when it is here
        ready = clock.now() if self.radio_mode == "tc" else clock.arrival(last.ready_t)
        hops = list(last.hops)
        if hops and hops[-1].get("k") == "tx":
            hop = hops[-1] = dict(hops[-1])  # the one record this UAV adds to (the others go on as they came)
            hop["bytes_received"] = asm.received
            if not clock.virtual:
                hop["arrived"] = arrived = clock.now()  # real: when the last byte was here
                # how late the bytes really arrived against the emulated radio: the timeline
                # absorbs it (the frame is ready at its modeled end), the record counts it
                hop["lag_s"] = max(0.0, arrived - hop["end"]) if clock.paced else 0.0
        # the compute thread acknowledges it once it has served the job (Compute._ack): not here,
        # in Zenoh's receiving thread, which a put blocked by back-pressure must never hold (two
        # UAVs sending each other frames would each wait for the other's reader)
        self._enqueue(self._cpu, ready, Job(last, asm.buffer, last.layer + 1, ready, hops, ack=True))

    def _reject(self, reason: str, detail: str = "") -> None:
        self.counters.rejected_frames += 1
        if self.rejections is not None:
            self.rejections.count(reason)
        if detail:
            self.log(detail)

    def _radio_loop(self) -> None:
        while True:
            tr = self._radio.get()
            if tr is None:
                return
            with self._tx_lock:
                self._send_logged(tr)

    def _send_logged(self, tr: Transfer) -> None:
        try:
            self._send(tr)
        except Exception as exc:
            self.log(traceback.format_exc())
            self._fail(tr.header, f"UAV {self.uav_id} failed sending: {type(exc).__name__}: {exc}")

    def _transmit(self, tr: Transfer) -> None:
        """A finished activation (or a captured image) goes out: with the native backend (no
        pacing) the calling thread sends it itself when the radio is idle, saving a thread
        hand-off (0.1-0.9 ms on 2 cores); otherwise (or when the radio is busy) it queues for the
        radio thread in readiness order. Inline, a frame may leave just before one the radio
        thread has taken but not begun."""
        clock = self.clock
        if not clock.paced and not clock.virtual and self._tx_lock.acquire(blocking=False):
            try:
                if not len(self._radio):
                    self._send_logged(tr)
                    return
            finally:
                self._tx_lock.release()
        self._enqueue(self._radio, tr.ready_t, tr)

    def _send(self, tr: Transfer) -> None:
        h = tr.header
        route = self.route_of(h)
        if route != h.route:  # rerouted while it waited: the next hop may have changed
            h = h.chunk(0, route=route, dest=route[h.layer])
            tr = Transfer(h, tr.data, tr.ready_t, tr.hops)
            if h.dest == self.uav_id:  # ... to this UAV itself (a new stage: in readiness order)
                self._enqueue(self._cpu, tr.ready_t, Job(h, tr.data, h.layer + 1, tr.ready_t, tr.hops))
                return
        dest = h.dest
        if dest not in self.rates:
            raise WireError(f"no link from UAV {self.uav_id} to UAV {dest} this slot")
        rate = self.rates[dest]
        total = len(tr.data)
        clock = self.clock
        kernel = self.radio_mode == "tc"  # the kernel shapes this link: no pacing here
        start = clock.now() if kernel else clock.begin(max(tr.ready_t, self._tx_free))
        end = start + transfer_s(total, rate)
        # chunks give the pacing its granularity; unpaced (native), the frame goes out whole: one
        # seal, one put, one verification instead of one per 2-64 kB
        chunk = int(min(MAX_CHUNK, max(MIN_CHUNK, rate / 8 * CHUNK_AIRTIME_S))) if clock.paced else max(total, 1)
        bounds = chunk_bounds(total, chunk)
        with self._held_lock:
            self.held[(h.request, h.layer)] = tr  # kept until the next hop acknowledges it
        view = memoryview(tr.data)
        sent = 0
        for n, (a, b) in enumerate(bounds):
            if not kernel:  # byte b can have crossed the emulated radio no earlier than start + 8 b / rho
                w0 = time.perf_counter()
                clock.wait_until(start + 8.0 * b / rate)
                self.counters.paced_s += time.perf_counter() - w0
            if n == len(bounds) - 1:
                # The emulated radio's timeline is the reference: bytes are released on it, and a
                # radio that fell behind it (the host did not schedule this thread in time) catches
                # up and is counted late, so host jitter is not added to the link. The record says
                # when the last byte really left, so a catch-up is visible, never hidden.
                # (a virtual clock has no real time: its last byte left at the modeled end)
                left = end if clock.virtual else clock.now()
                if not clock.paced:  # native: the transfer ends when the host has sent it
                    end = left
                late = clock.paced and not clock.virtual and not kernel and left > end + LATE_TOLERANCE_S
                self.counters.late_transfers += late
                hop = {"k": "tx", "from": self.uav_id, "to": dest, "layer": h.layer, "bytes_sent": sent + (b - a),
                       "rho_bps": rate, "start": start, "end": end, "left": left, "late": bool(late),
                       "radio": "tc" if kernel else "app"}
                att = h.chunk(a, ready_t=end, sent_bytes=sent + (b - a), hops=tuple(tr.hops + [hop]))
            else:
                att = h.chunk(a)
            # a frame sent whole goes as the bytes it is (a memoryview would be copied to bytes)
            self.transport.send_chunk(dest, att.to_bytes(), tr.data if (a, b) == (0, total) else view[a:b])
            sent += b - a
        self._tx_free = end
        self.counters.bytes_sent += sent
        self.counters.frames_sent += 1
