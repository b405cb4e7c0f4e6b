"""A UAV's radio: transfers paced at the channel's data rate.

One radio thread serves transfers from the UAV's radio queue (:class:`devices.staging.Staging`)
in order of readiness; a transfer of K bytes takes 8 K / rho seconds, rho from
:func:`splitinfer.core.channel.rate_table_bps` for the current cells; the bytes really flow at
that rate: the frame goes out in chunks, each released when the emulated radio has had time to
send it. Under the ``tc`` radio the kernel shapes each link instead (see
:mod:`splitinfer.runtime.shaping`): the frame goes out at once, and it is ready at the receiver
when it really arrived. Frames arrive at the other end's :mod:`devices.receiver`.

:class:`Radio` owns the radio thread's work (:meth:`Radio.serve`; the UAV starts the thread),
the channel and grid, the swarm's cells and the link rates they give this UAV this slot, the
radio mode (``app``: paced here; ``tc``: by the kernel), and the time the radio is free again. What it sends it holds in :class:`devices.custody.Custody` until the
next hop acknowledges it; a transfer whose request was rerouted to this UAV itself goes back to
the compute queue; a failure goes to ``fail``.
"""
from __future__ import annotations

import threading
import time
import traceback
from typing import Callable

from devices.counters import Counters
from devices.custody import Custody
from devices.queues import Job, Transfer
from devices.staging import Staging
from splitinfer.core.channel import Channel, Grid, rate_table_bps, transfer_s
from splitinfer.core.wire import FrameHeader, WireError, chunk_bounds

#: A frame goes out in chunks that each take about this long on the emulated radio ...
CHUNK_AIRTIME_S = 0.004
#: ... but no smaller or larger than these (per-put overhead vs. pacing granularity).
MIN_CHUNK, MAX_CHUNK = 2048, 65536
#: A transfer whose last chunk is ready to leave later than this past its modeled end is late.
LATE_TOLERANCE_S = 0.0005


class Radio:
    """The radio thread's work: transfers paced at this slot's link rates, or handed to the kernel."""

    def __init__(self, uav_id: int, counters: Counters, custody: Custody, staging: Staging, transport,
                 fail: Callable[[FrameHeader, str], None], log: Callable[[str], None]) -> None:
        self.uav_id = uav_id
        self.counters = counters
        self.custody = custody
        self.staging = staging  # its radio queue is this thread's; a transfer rerouted here goes to_compute
        self.queue = staging.radio
        self.transport = transport  # send_chunk
        self.fail = fail
        self.log = log
        self.clock = None  # set by the UAV with every part's
        self.channel: Channel | None = None
        self.grid: Grid | None = None
        self.cells: dict[int, int] = {}  # uav -> its cell, this slot
        self.rates: dict[int, float] = {}  # dest uav -> bits per second, this slot
        self.mode = "app"  # "app": chunks released at rho here; "tc": the kernel shapes the link
        self._free_at = 0.0
        self._lock = threading.Lock()  # one transfer at a time: the radio thread's, or an inline one

    def configure(self, channel: Channel, grid: Grid, mode: str) -> None:
        self.channel, self.grid, self.mode = channel, grid, mode

    def move_to(self, cells: dict[int, int]) -> None:
        """The swarm's cells this slot, and so the rate of every link from this UAV."""
        self.cells = cells
        table = rate_table_bps(self.channel, self.grid, cells)
        self.rates = {k: r for (i, k), r in table.items() if i == self.uav_id}

    def reset_timeline(self) -> None:
        """The emulated timeline starts again: the radio is free from t = 0."""
        self._free_at = 0.0

    def serve(self) -> None:
        """The radio thread: transfers in order of readiness, until the queue closes."""
        while True:
            tr = self.queue.get()
            if tr is None:
                return
            with self._lock:
                self._send_logged(tr)

    def _send_logged(self, tr: Transfer) -> None:
        try:
            self.send(tr)
        except Exception as exc:
            self.log(traceback.format_exc())
            self.fail(tr.header, f"UAV {self.uav_id} failed sending: {type(exc).__name__}: {exc}")

    def transmit(self, tr: Transfer) -> None:
        """A finished activation (or a captured image) goes out: with the native backend (no
        pacing) the calling thread sends it itself when the radio is idle, saving a thread
        hand-off (0.1-0.9 ms on 2 cores); otherwise (or when the radio is busy) it queues for the
        radio thread in readiness order. Inline, a frame may leave just before one the radio
        thread has taken but not begun."""
        clock = self.clock
        if not clock.paced and not clock.virtual and self._lock.acquire(blocking=False):
            try:
                if not len(self.queue):
                    self._send_logged(tr)
                    return
            finally:
                self._lock.release()
        self.staging.to_radio(tr)

    def send(self, tr: Transfer) -> None:
        """One transfer, now: its chunks released at this slot's rate (or all at once)."""
        h = tr.header
        route = self.custody.route_of(h)
        if route != h.route:  # rerouted while it waited: the next hop may have changed
            h = h.chunk(0, route=route, dest=route[h.layer])
            tr = Transfer(h, tr.data, tr.ready_t, tr.hops)
            if h.dest == self.uav_id:  # ... to this UAV itself (a new stage: in readiness order)
                self.staging.to_compute(Job(h, tr.data, h.layer + 1, tr.ready_t, tr.hops))
                return
        dest = h.dest
        if dest not in self.rates:
            raise WireError(f"no link from UAV {self.uav_id} to UAV {dest} this slot")
        rate = self.rates[dest]
        total = len(tr.data)
        clock = self.clock
        kernel = self.mode == "tc"  # the kernel shapes this link: no pacing here
        start = clock.now() if kernel else clock.begin(max(tr.ready_t, self._free_at))
        end = start + transfer_s(total, rate)
        # chunks give the pacing its granularity; unpaced (native), the frame goes out whole: one
        # seal, one put, one verification instead of one per 2-64 kB
        chunk = int(min(MAX_CHUNK, max(MIN_CHUNK, rate / 8 * CHUNK_AIRTIME_S))) if clock.paced else max(total, 1)
        bounds = chunk_bounds(total, chunk)
        self.custody.hold(tr)  # kept until the next hop acknowledges it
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
        self._free_at = end
        self.counters.bytes_sent += sent
        self.counters.frames_sent += 1
