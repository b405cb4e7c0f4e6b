"""One emulated UAV: its layers, its throttled compute, its paced radio, all in one object.

The object behaves exactly like the discrete-event model in :mod:`splitinfer.latency`:

- one compute thread serves *jobs* (a request's run of consecutive layers on this UAV) in
  order of readiness, each run to completion; every layer is computed for real with torch, then
  the thread waits until the layer's modeled end, c_j / e_i after it started; a layer whose real
  compute took longer than c_j / e_i is an *overrun* (counted, and the timeline slips);
- one radio thread serves transfers in order of readiness; a transfer of K bytes takes
  8 K / rho seconds, rho from :func:`splitinfer.channel.rate_table_bps` for the current cells;
  the bytes really flow at that rate: the frame goes out in chunks, each released when the
  emulated radio has had time to send it;
- a worker holds only the layers the current slot's plan gives it and refuses a set whose
  weights exceed its memory budget.

Nothing here knows Zenoh: the object talks through a *transport* (``send_chunk``,
``send_ctl``, ``send_up``), so several UAVs could later share one process, each still
throttled, paced and failing on its own.
"""
from __future__ import annotations

import heapq
import itertools
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from splitinfer.channel import Channel, Grid, rate_table_bps, transfer_s
from splitinfer.config import DeviceKind
from splitinfer.wire import (FrameHeader, Reassembly, WireError, bytes_tensor, chunk_bounds,
                             encode_msg, tensor_bytes)

#: A frame goes out in chunks that each take about this long on the emulated radio ...
CHUNK_AIRTIME_S = 0.004
#: ... but no smaller or larger than these (per-put overhead vs. pacing granularity).
MIN_CHUNK, MAX_CHUNK = 2048, 65536


class Transport(Protocol):
    def send_chunk(self, dest: int, header: bytes, payload: bytes | memoryview) -> None: ...
    def send_ctl(self, dest: int, message: bytes, payload: bytes | None = None) -> None: ...
    def send_up(self, message: bytes, payload: bytes | None = None) -> None: ...


@dataclass(order=True)
class _Queued:
    ready_t: float
    seq: int
    item: Any = field(compare=False)


#: A transfer whose last chunk is ready to leave later than this past its modeled end is late.
LATE_TOLERANCE_S = 0.0005


@dataclass
class _Task:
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


@dataclass
class Transfer:
    header: FrameHeader  # what the receiver will read (layer, dtype, shape, route ...)
    data: bytes
    ready_t: float
    hops: list


@dataclass
class Counters:
    jobs: int = 0
    layers: int = 0
    overruns: int = 0
    overrun_s: float = 0.0
    late_layers: int = 0
    late_transfers: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    rejected_frames: int = 0
    stale_frames: int = 0

    def to_json(self) -> dict:
        return dict(self.__dict__)


class Uav:
    """The state of one emulated UAV: identity, budget, loaded layers, queues and counters."""

    def __init__(self, uav_id: int, kind: DeviceKind, transport: Transport,
                 memory_bytes: int | None = None, log: Callable[[str], None] | None = None) -> None:
        self.uav_id = uav_id
        self.kind = kind
        self.memory_bytes = kind.memory_bytes if memory_bytes is None else memory_bytes
        self.transport = transport
        self.log = log or (lambda _msg: None)
        self.counters = Counters()
        self.run: str | None = None
        self.units: dict[int, Any] = {}  # paper layer -> nn.Sequential
        self.rates: dict[int, float] = {}  # dest uav -> bits per second, this slot
        self.cells: dict[int, int] = {}
        self.held: dict[tuple[int, int], bytes] = {}  # (request, layer) -> bytes until acked
        self._held_lock = threading.Lock()
        self._inflight: dict[tuple[int, int, int], Reassembly] = {}
        self._cpu = ReadyQueue()
        self._radio = ReadyQueue()
        self._cpu_free = 0.0
        self._tx_free = 0.0
        self._threads: list[threading.Thread] = []
        self.clock = None
        self.stopped = threading.Event()

    # --- life cycle ----------------------------------------------------------------------------

    def start(self) -> None:
        for name, target in (("compute", self._compute_loop), ("radio", self._radio_loop)):
            t = threading.Thread(target=target, name=f"uav{self.uav_id}-{name}", daemon=True)
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        self.stopped.set()
        self._cpu.close()
        self._radio.close()

    def join(self, timeout: float = 2.0) -> None:
        for t in self._threads:
            t.join(timeout)

    # --- control -------------------------------------------------------------------------------

    def on_ctl(self, msg: dict, payload: bytes | None) -> None:
        kind = msg["type"]  # configure and stop are handled by the worker's control loop
        if kind == "slot":
            self.enter_slot(msg)
        elif kind == "capture":
            self.capture(msg, payload)
        elif kind == "ack":
            with self._held_lock:
                self.held.pop((msg["request"], msg["layer"]), None)
        else:
            raise WireError(f"unknown control message {kind!r}")

    def configure(self, msg: dict) -> None:
        import torch

        from splitinfer.config import ChannelConfig, GridConfig
        from splitinfer.nets import UnitSpec, default_weights, read_state_dict

        self.run = msg["run"]
        self.net = msg["net"]
        self.seed = int(msg["seed"])
        self.specs = {s["index"]: UnitSpec.from_json(s) for s in msg["specs"]}
        self.mults = {int(j): float(c) for j, c in msg["mults"].items()}
        self.in_shapes = {int(j): tuple(v) for j, v in msg["in_shapes"].items()}
        self.n_layers = len(self.specs)
        self.clock_name = msg["clock"]
        from devices.clock import make_clock

        self.clock = make_clock(self.clock_name)
        self.channel: Channel = ChannelConfig(**msg["channel"]).channel()
        self.grid: Grid = GridConfig(**msg["grid"]).grid()
        weights = msg["weights"]
        self.weights_source = weights
        self.state = None
        if weights["mode"] == "bundled":
            path = default_weights(self.net)
            self.state = read_state_dict(path) if path is not None else None
            self.state_source = str(path)
        elif weights["mode"] == "file":
            self.state = read_state_dict(weights["path"])
            self.state_source = weights["path"]
        self.units = {}
        self._param_bytes = {int(j): int(b) for j, b in msg["weight_bytes"].items()}  # m_j, from the cost model
        self._cpu_free = self._tx_free = 0.0
        torch.set_grad_enabled(False)
        self._prime()
        import gc

        gc.collect()
        gc.freeze()  # start-up objects never need scanning again: fewer, shorter GC pauses mid-job

    def _prime(self) -> None:
        """Pay torch's one-time set-up (meta build, first conv / linear) before the first slot."""
        import torch
        from torch import nn

        for module, shape in ((nn.Conv2d(3, 4, 3, device="meta"), (1, 3, 8, 8)), (nn.Linear(8, 4, device="meta"), (1, 8))):
            m = module.to_empty(device="cpu")
            with torch.inference_mode():
                nn.Sequential(m, nn.ReLU(), *( [nn.MaxPool2d(2)] if len(shape) == 4 else [])).eval()(torch.zeros(shape))

    def enter_slot(self, msg: dict) -> None:
        """New positions and the layers to hold for this slot: load, keep, drop, or refuse."""
        from splitinfer.nets import build_unit

        self.cells = {int(u): int(c) for u, c in msg["positions"].items()}
        table = rate_table_bps(self.channel, self.grid, self.cells)
        self.rates = {k: r for (i, k), r in table.items() if i == self.uav_id}
        hold = sorted(int(j) for j in msg["hold"])
        need = sum(self._param_bytes[j] for j in hold)
        reply = {"slot": msg["slot"], "uav": self.uav_id, "hold": hold, "weight_bytes": need}
        if need > self.memory_bytes:
            self.units = {}  # a refusing UAV holds nothing: its requests must not run half-loaded
            reason = (f"UAV {self.uav_id} ({self.kind.name}) refuses layers {hold}: weights "
                      f"{need:,} bytes exceed its memory budget of {self.memory_bytes:,} bytes")
            self.log(reason)
            self.transport.send_up(encode_msg("slot_ready", ok=False, reason=reason, **reply))
            return
        for j in [j for j in self.units if j not in hold]:
            del self.units[j]
        t0 = time.perf_counter()
        fresh = {}
        for j in hold:
            if j not in self.units:
                fresh[j] = build_unit(self.specs[j], self.net, self.seed, self.state, getattr(self, "state_source", ""))
        self._warm_up(fresh)
        self.units.update(fresh)
        self._cpu_free = self._tx_free = 0.0
        self.transport.send_up(encode_msg("slot_ready", ok=True, load_s=time.perf_counter() - t0, **reply))

    def _warm_up(self, units: dict[int, Any], timeout_s: float = 30.0) -> None:
        """Untimed passes of new layers *on the compute thread*, before the slot is confirmed.

        torch's lazy first-call set-up is per thread too: warmed on the control thread, a
        layer's first real job still ran up to 50x its modeled time and delayed every request
        queued behind it.
        """
        import torch

        def passes() -> None:
            with torch.inference_mode():
                for _ in range(2):
                    for j, unit in units.items():
                        unit(torch.zeros((1, *self.in_shapes[j])))

        if units:
            done = threading.Event()
            self._cpu.put(float("-inf"), _Task(passes, done))
            done.wait(timeout_s)

    def capture(self, msg: dict, image: bytes | None) -> None:
        """The camera: this UAV takes the image, and the request starts here."""
        if image is None:
            raise WireError("capture without an image")
        capture_t = float(msg["capture_t"]) if self.clock.virtual else self.clock.now()
        route = tuple(int(u) for u in msg["route"])
        header = FrameHeader(run=msg["run"], request=int(msg["request"]), source=self.uav_id, route=route,
                             layer=0, dtype=msg["dtype"], shape=tuple(msg["shape"]), length=len(image),
                             sender=self.uav_id, dest=route[0], capture_t=capture_t, ready_t=capture_t)
        header.check()
        if route[0] == self.uav_id:
            self._cpu.put(capture_t, Job(header, image, 1, capture_t, []))
        else:
            self._radio.put(capture_t, Transfer(header, image, capture_t, []))

    # --- data ----------------------------------------------------------------------------------

    def on_chunk(self, attachment: bytes, payload: bytes) -> None:
        try:
            header = FrameHeader.from_bytes(attachment)
        except WireError as exc:
            self.counters.rejected_frames += 1
            self.log(f"rejected frame: {exc}")
            return
        if header.run != self.run or header.dest != self.uav_id:
            self.counters.stale_frames += 1
            return
        key = (header.request, header.layer, header.sender)
        self.counters.bytes_received += len(payload)
        try:
            asm = self._inflight.get(key)
            if asm is None:
                asm = self._inflight[key] = Reassembly(header)
            done = asm.add(header, payload)
        except WireError as exc:
            self._inflight.pop(key, None)
            self.counters.rejected_frames += 1
            self._fail(header, f"UAV {self.uav_id} rejected a frame: {exc}")
            return
        if not done:
            return
        del self._inflight[key]
        self.counters.frames_received += 1
        last = asm.header
        ready = self.clock.arrival(last.ready_t)
        hops = [dict(h) for h in last.hops]
        if hops and hops[-1].get("k") == "tx":
            hops[-1]["bytes_received"] = asm.received
            if not self.clock.virtual:
                hops[-1]["arrived"] = time.time()  # real: when the last byte was here
        self.transport.send_ctl(last.sender, encode_msg("ack", run=last.run, request=last.request,
                                                        layer=last.layer, uav=self.uav_id))
        self._cpu.put(ready, Job(last, asm.buffer, last.layer + 1, ready, hops))

    # --- compute -------------------------------------------------------------------------------

    def _compute_loop(self) -> None:
        while True:
            job = self._cpu.get()
            if job is None:
                return
            if isinstance(job, _Task):
                job.run()
                continue
            try:
                self._run_job(job)
            except Exception as exc:  # a failing layer fails its request, never the worker
                self.log(traceback.format_exc())
                self._fail(job.header, f"UAV {self.uav_id} failed computing: {type(exc).__name__}: {exc}")

    def _run_job(self, job: Job) -> None:
        import torch

        h = job.header
        route = h.route
        layers = []
        j = job.first
        while j <= len(route) and route[j - 1] == self.uav_id:
            layers.append(j)
            j += 1
        if not layers:
            raise WireError(f"request {h.request}: layer {job.first} is not routed to UAV {self.uav_id}")
        missing = [j for j in layers if j not in self.units]
        if missing:
            self._fail(h, f"UAV {self.uav_id} does not hold layer(s) {missing}")
            return
        x = bytes_tensor(h.dtype, h.shape, job.data)
        e = self.kind.mults_per_s
        start = max(job.ready_t, self._cpu_free)
        deadline = t = start
        overruns, overrun_s, real_total = 0, 0.0, 0.0
        with torch.inference_mode():
            for j in layers:
                modeled = self.mults[j] / e
                r0 = time.perf_counter()
                x = self.units[j](x)
                real = time.perf_counter() - r0
                real_total += real
                if real > modeled:  # the host is slower than the emulated device on this layer
                    overruns += 1
                    overrun_s += real - modeled
                deadline += modeled
        # The job (this UAV's run of consecutive layers) is due sum c_j / e after it started, as
        # in the model; nothing observes the boundaries inside it, so it waits once, at its end.
        t, late = self.clock.finish(deadline)
        self.counters.late_layers += late
        self._cpu_free = t
        c = self.counters
        c.jobs += 1
        c.layers += len(layers)
        c.overruns += overruns
        c.overrun_s += overrun_s
        hops = job.hops + [{"k": "cpu", "uav": self.uav_id, "layers": layers, "start": start, "end": t,
                            "real_s": real_total, "overruns": overruns}]
        last = layers[-1]
        if last == len(route):
            self._decide(h, x, t, hops)
            return
        dtype, shape, data = tensor_bytes(x)
        out = FrameHeader(run=h.run, request=h.request, source=h.source, route=route, layer=last,
                          dtype=dtype, shape=shape, length=len(data), sender=self.uav_id,
                          dest=route[last], capture_t=h.capture_t)
        self._radio.put(t, Transfer(out, data, t, hops))

    def _decide(self, h: FrameHeader, logits, end_t: float, hops: list) -> None:
        decision_t = self.clock.now() if not self.clock.virtual else end_t
        dtype, shape, data = tensor_bytes(logits)
        self.transport.send_up(encode_msg(
            "result", run=h.run, request=h.request, uav=self.uav_id, capture_t=h.capture_t,
            decision_t=decision_t, decided=int(logits.argmax()), dtype=dtype, shape=list(shape), hops=hops,
        ), data)

    def _fail(self, h: FrameHeader, reason: str) -> None:
        self.transport.send_up(encode_msg("failed", run=h.run, request=h.request, uav=self.uav_id,
                                          reason=reason))

    # --- radio ---------------------------------------------------------------------------------

    def _radio_loop(self) -> None:
        while True:
            tr = self._radio.get()
            if tr is None:
                return
            try:
                self._send(tr)
            except Exception as exc:
                self.log(traceback.format_exc())
                self._fail(tr.header, f"UAV {self.uav_id} failed sending: {type(exc).__name__}: {exc}")

    def _send(self, tr: Transfer) -> None:
        h = tr.header
        dest = h.dest
        if dest not in self.rates:
            raise WireError(f"no link from UAV {self.uav_id} to UAV {dest} this slot")
        rate = self.rates[dest]
        total = len(tr.data)
        start = max(tr.ready_t, self._tx_free)
        end = start + transfer_s(total, rate)
        chunk = int(min(MAX_CHUNK, max(MIN_CHUNK, rate / 8 * CHUNK_AIRTIME_S)))
        bounds = chunk_bounds(total, chunk)
        with self._held_lock:
            self.held[(h.request, h.layer)] = tr.data  # kept until the next hop acknowledges it
        view = memoryview(tr.data)
        sent = 0
        for n, (a, b) in enumerate(bounds):
            # byte b can have crossed the emulated radio no earlier than start + 8 b / rho
            self.clock.wait_until(start + 8.0 * b / rate)
            if n == len(bounds) - 1:
                # The emulated radio's timeline is the reference: bytes are released on it, and a
                # radio that fell behind it (the host did not schedule this thread in time) catches
                # up and is counted late, so host jitter is not added to the link. The record says
                # when the last byte really left, so a catch-up is visible, never hidden.
                left = self.clock.now()
                late = (not self.clock.virtual) and left > end + LATE_TOLERANCE_S
                self.counters.late_transfers += late
                hop = {"k": "tx", "from": self.uav_id, "to": dest, "layer": h.layer, "bytes_sent": sent + (b - a),
                       "rho_bps": rate, "start": start, "end": end, "left": left, "late": bool(late)}
                att = h.chunk(a, ready_t=end, sent_bytes=sent + (b - a), hops=tuple(tr.hops + [hop]))
            else:
                att = h.chunk(a)
            self.transport.send_chunk(dest, att.to_bytes(), view[a:b])
            sent += b - a
        self._tx_free = end
        self.counters.bytes_sent += sent
        self.counters.frames_sent += 1

    def stats(self) -> dict:
        with self._held_lock:
            held = len(self.held)
        return {**self.counters.to_json(), "held_frames": held, "units": sorted(self.units)}
