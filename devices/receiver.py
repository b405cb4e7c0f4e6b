"""A UAV's receiving side: the chunks that arrive, checked and reassembled, and when each frame is ready.

Arriving chunks (already unsealed by the worker, :mod:`devices.hosted`) are checked against the
run and this UAV, reassembled per (request, layer, sender) in a bounded
:class:`~splitinfer.core.wire.Inbox` (shapes the net really produces, a few frames, a timeout),
and a whole activation becomes a :class:`~devices.queues.Job` for the compute thread, ready at
its modeled arrival: the sender's modeled end (:meth:`devices.clock.RealClock.arrival`), or,
where the kernel shapes the link (the ``tc`` radio), when it really arrived.

:class:`Receiver` owns the run it accepts frames of, the frames being reassembled, and the
counts of what it rejected (also counted per reason in the process's
:class:`~splitinfer.core.auth.Rejections`). The job it makes is the UAV's to queue; the compute
thread acknowledges the frame once it has served the job (:mod:`devices.compute`): not here, in
Zenoh's receiving thread, which a put blocked by back-pressure must never hold (two UAVs sending
each other frames would each wait for the other's reader).
"""
from __future__ import annotations

from typing import Callable

from devices.counters import Counters
from devices.queues import Job
from splitinfer.core.wire import FrameHeader, Inbox, WireError

#: Frames open at once on one UAV, and their bytes in multiples of the net's largest activation.
INBOX_FRAMES, INBOX_ACTIVATIONS = 32, 8


class Receiver:
    """Chunks in, whole frames out as jobs."""

    def __init__(self, uav_id: int, counters: Counters, rejections, fail: Callable[[FrameHeader, str], None],
                 log: Callable[[str], None]) -> None:
        self.uav_id = uav_id
        self.counters = counters
        self.rejections = rejections  # the process's splitinfer.core.auth.Rejections, or None
        self.fail = fail
        self.log = log
        self.clock = None  # set by the UAV with every part's
        self.run: str | None = None  # frames of any other run are stale
        self.inbox: Inbox | None = None  # made at configure, when the net's shapes are known
        self.kernel_shaped = False  # the tc radio: a frame is ready when it is here

    def configure(self, shapes: dict[int, tuple[int, ...]], largest: int, kernel_shaped: bool) -> None:
        """The net's frames: ``shapes[L]`` is the shape of layer L's output (0: the image), the
        largest of them ``largest`` bytes."""
        self.inbox = Inbox(shapes.get, INBOX_FRAMES, INBOX_ACTIVATIONS * largest)
        self.kernel_shaped = kernel_shaped

    def on_chunk(self, attachment: bytes, payload: bytes, sender: int | None = None) -> Job | None:
        """One chunk (already unsealed: ``sender`` is who sealed it): the job of its frame once the
        frame is whole, else None. Nothing it holds can do more than fail its request."""
        try:
            header = FrameHeader.from_bytes(attachment)
        except WireError as exc:
            self._reject("frame-header", f"rejected frame: {exc}")
            return None
        if header.run != self.run or header.dest != self.uav_id or self.inbox is None:
            self.counters.stale_frames += 1
            self._reject("frame-stale")
            return None
        if sender is not None and header.sender != sender:
            self._reject("frame-sender", f"frame claims sender {header.sender}, sealed by {sender}")
            return None
        self.counters.bytes_received += len(payload)
        try:
            asm = self.inbox.add(header, payload)
        except WireError as exc:
            self._reject("frame-bounds", f"rejected frame: {exc}")
            self.fail(header, f"UAV {self.uav_id} rejected a frame: {exc}")
            return None
        if asm is None:
            return None
        self.counters.frames_received += 1
        last = asm.header
        clock = self.clock
        # a kernel-shaped link delivers at the shaped time itself: the frame is ready when it is here
        ready = clock.now() if self.kernel_shaped else clock.arrival(last.ready_t)
        hops = list(last.hops)
        if hops and hops[-1].get("k") == "tx":
            hop = hops[-1] = dict(hops[-1])  # the one record this UAV adds to (the others go on as they came)
            hop["bytes_received"] = asm.received
            if not clock.virtual:
                hop["arrived"] = arrived = clock.now()  # real: when the last byte was here
                # how late the bytes really arrived against the emulated radio: the timeline
                # absorbs it (the frame is ready at its modeled end), the record counts it
                hop["lag_s"] = max(0.0, arrived - hop["end"]) if clock.paced else 0.0
        return Job(last, asm.buffer, last.layer + 1, ready, hops, ack=True)  # acknowledged once served

    def _reject(self, reason: str, detail: str = "") -> None:
        self.counters.rejected_frames += 1
        if self.rejections is not None:
            self.rejections.count(reason)
        if detail:
            self.log(detail)

