"""One emulated UAV: its parts, composed, and the control messages that drive them.

The UAV behaves exactly like the discrete-event model in :mod:`splitinfer.core.latency`. It is
made of parts that each own their state and talk through their constructor arguments and
public methods:

- :class:`devices.staging.Staging`: the compute and radio ready queues, and the stages parked
  under the virtual clock;
- :class:`devices.compute.Compute`: the compute thread, running a request's run of
  consecutive layers for real with torch, throttled to c_j / e_i;
- :class:`devices.radio.Radio`: the radio thread, sending transfers paced at 8 K / rho;
- :class:`devices.receiver.Receiver`: arriving chunks, reassembled into frames ready at their
  modeled arrival;
- :class:`devices.layers.Layers`: the layers the current slot's plan gives this UAV;
- :class:`devices.custody.Custody`: the frames held for a resend, each request's progress here
  and the reroutes;
- :class:`devices.counters.Counters`: what the parts count.

:class:`Uav` itself owns who the UAV is (id, kind, memory budget), the net's shape (its layer
count and input shapes), the clock every part keeps time on, and the life cycle: ``configure``
(a reset between sessions too), ``slot`` (load, keep, drop, or refuse a set of layers whose
weights exceed the memory budget), ``capture`` (a request starts here), ``reroute``, ``stop``.

A request's way through one UAV: :meth:`Uav.capture` (the camera) or :meth:`Uav.on_chunk` (a
peer's frame, once :meth:`devices.receiver.Receiver.on_chunk` has it whole) stages a job
(:meth:`devices.staging.Staging.to_compute`); :meth:`devices.compute.Compute.run_job` runs this
UAV's layers of it and hands the activation to :meth:`devices.radio.Radio.transmit` (given to
the compute part below as ``transmit``), or at the request's last layer sends its decision up;
:meth:`devices.radio.Radio.send` releases the frame's chunks through the transport.

Nothing here knows Zenoh: the UAV talks through a *transport* (``send_chunk``, ``send_ctl``,
``send_up``), so several UAVs can share one process, each still throttled, paced and failing on
its own (:mod:`devices.hosted`).
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable, Protocol

from devices.compute import Compute, prime_torch
from devices.counters import Counters
from devices.custody import Custody
from devices.layers import Layers
from devices.memory import process_memory
from devices.queues import Job, Transfer
from devices.radio import Radio
from devices.receiver import Receiver
from devices.staging import Staging
from splitinfer.core.config import DeviceKind
from splitinfer.core.messages import encode_msg
from splitinfer.core.wire import FrameHeader, WireError


class Transport(Protocol):
    def send_chunk(self, dest: int, header: bytes, payload: bytes | memoryview) -> None: ...
    def send_ctl(self, dest: int, message: bytes, payload: bytes | None = None) -> None: ...
    def send_up(self, message: bytes, payload: bytes | None = None) -> None: ...


class Uav:
    """One emulated UAV: identity, budget, clock, and the parts that do its work."""

    def __init__(self, uav_id: int, kind: DeviceKind, transport: Transport, memory_bytes: int | None = None,
                 log: Callable[[str], None] | None = None, rejections=None) -> None:
        self.uav_id = uav_id
        self.kind = kind
        self.memory_bytes = kind.memory_bytes if memory_bytes is None else memory_bytes
        self.transport = transport
        self.log = log or (lambda _msg: None)
        self.counters = Counters()
        self.n_layers = 0
        self.in_shapes: dict[int, tuple[int, ...]] = {}  # layer j's input shape, batch 1 left out
        self.clock_name: str | None = None  # real, virtual or native: set at configure
        self.staging = Staging(uav_id, transport.send_up)
        self.custody = Custody()
        self.layers = Layers()
        self.receiver = Receiver(uav_id, self.counters, rejections, self.fail, self.log)
        self.radio = Radio(uav_id, self.counters, self.custody, self.staging, transport, self.fail, self.log)
        self.compute = Compute(uav_id, kind, self.counters, self.layers, self.custody, self.staging, transport,
                               transmit=self.radio.transmit, fail=self.fail, log=self.log)
        self._clock = None
        self._threads: list[threading.Thread] = []

    @property
    def clock(self):
        return self._clock

    @clock.setter
    def clock(self, clock) -> None:
        """Every part keeps time on the UAV's clock: setting it hands it to each."""
        self._clock = clock
        for part in (self.staging, self.receiver, self.radio, self.compute):
            part.clock = clock

    # --- life cycle ----------------------------------------------------------------------------

    def start(self) -> None:
        for name, serve in (("compute", self.compute.serve), ("radio", self.radio.serve)):
            t = threading.Thread(target=serve, name=f"uav{self.uav_id}-{name}", daemon=True)
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        self.staging.close()  # both threads' queues: each thread ends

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
            self.custody.acked(msg["request"], msg["layer"])
        elif kind == "locate":
            has = self.custody.locate(msg["requests"])
            self.transport.send_up(encode_msg("located", uav=self.uav_id, has=has))
        elif kind == "reroute":
            self.reroute(int(msg["request"]), tuple(int(u) for u in msg["route"]))
        elif kind == "warm":  # a peer's first shared-memory sample: Zenoh mapped its segment, nothing to do
            pass
        elif kind == "ping":  # the coordinator measures the host's per-hop overhead
            self.transport.send_up(encode_msg("pong", uav=self.uav_id, n=msg.get("n")))
        elif kind == "dilation":  # chosen at start-up (--time-dilation auto), before the first slot
            from devices.clock import make_clock

            self.clock = make_clock(self.clock_name, float(msg["dilation"]))
        elif kind == "go":  # virtual clock: the coordinator releases the swarm's next stage
            self.staging.release(int(msg["request"]))
        else:
            raise WireError(f"unknown control message {kind!r}")

    def configure(self, msg: dict) -> None:
        import torch

        from devices.clock import make_clock
        from splitinfer.core.config import ChannelConfig, GridConfig

        # a configure is also the reset between sessions: nothing of an earlier run survives it
        self.receiver.run = msg["run"]
        self.staging.clear()
        self.custody.clear()
        self.in_shapes = {int(j): tuple(int(d) for d in v) for j, v in msg["in_shapes"].items()}
        self.n_layers = len(msg["specs"])
        self.compute.configure({int(j): float(c) for j, c in msg["mults"].items()}, self.in_shapes)
        # frame for layer L (L's output; 0: the image) has the next layer's input shape, batch 1
        shapes = {j - 1: (1, *shape) for j, shape in self.in_shapes.items()}
        largest = max(4 * math.prod(sh) for sh in shapes.values())
        reserve = getattr(self.transport, "reserve", None)
        if reserve is not None:  # a transport with a shared-memory pool: sized for this net's frames
            reserve(largest)
        self.clock_name = msg["clock"]
        self.clock = make_clock(self.clock_name, float(msg.get("dilation", 1.0)))
        # "app": the radio releases chunks at rho; "tc": the kernel shapes the link, frames go out at once
        radio = msg.get("radio", "app")
        if radio not in ("app", "tc"):
            raise WireError(f"configure: unknown radio {radio!r}")
        self.receiver.configure(shapes, largest, kernel_shaped=radio == "tc")
        self.radio.configure(ChannelConfig(**msg["channel"]).channel(), GridConfig(**msg["grid"]).grid(), radio)
        self.layers.configure(msg)
        self.custody.clear()  # a worker configured again (it rejoined) starts clean
        self.compute.reset_timeline()
        self.radio.reset_timeline()
        with torch.no_grad():  # not set_grad_enabled(False): that would stay set in the caller's thread
            prime_torch()
        import gc

        gc.collect()
        gc.freeze()  # start-up objects never need scanning again: fewer, shorter GC pauses mid-job

    def enter_slot(self, msg: dict) -> None:
        """New positions and the layers to hold for this slot: load, keep, drop, or refuse."""
        self.radio.move_to({int(u): int(c) for u, c in msg["positions"].items()})
        hold = sorted(int(j) for j in msg["hold"])
        uses = [int(j) for j in msg["uses"]]  # one entry per request's layer
        need = self.layers.weight_bytes(uses)
        reply = {"slot": msg["slot"], "uav": self.uav_id, "hold": hold, "weight_bytes": need}
        if need > self.memory_bytes:
            self.layers.drop_all()
            reason = (f"UAV {self.uav_id} ({self.kind.name}) refuses layers {hold}: weights "
                      f"{need:,} bytes exceed its memory budget of {self.memory_bytes:,} bytes")
            self.log(reason)
            self.transport.send_up(encode_msg("slot_ready", ok=False, reason=reason, **reply))
            return
        self.layers.keep_only(hold)
        t0 = time.perf_counter()
        fresh = self.layers.build(hold)
        # what the process really holds, beside the cost model's m_j: the same refusal applies
        real = self.layers.bytes_with(fresh)
        reply.update(real_weight_bytes=real, budget_bytes=self.memory_bytes)
        if real > self.memory_bytes:
            self.layers.drop_all()
            del fresh
            reason = (f"UAV {self.uav_id} ({self.kind.name}) refuses layers {hold}: the weight tensors it "
                      f"would hold take {real:,} bytes, over its memory budget of {self.memory_bytes:,} bytes")
            self.log(reason)
            self.transport.send_up(encode_msg("slot_ready", ok=False, reason=reason, **reply, **process_memory()))
            return
        self.compute.warm_up(fresh)
        self.layers.add(fresh)
        self.compute.reset_timeline()
        self.radio.reset_timeline()
        self.transport.send_up(encode_msg("slot_ready", ok=True, load_s=time.perf_counter() - t0, fresh=sorted(fresh),
                                          **reply, **process_memory()))

    # --- a request's way through this UAV ------------------------------------------------------

    def capture(self, msg: dict, image: bytes | None) -> None:
        """The camera: this UAV takes the image, and the request starts here."""
        if image is None:
            raise WireError("capture without an image")
        capture_t = float(msg["capture_t"]) if self.clock.virtual else self.clock.now()
        route = tuple(int(u) for u in msg["route"])
        want = (1, *self.in_shapes[1])
        if tuple(msg["shape"]) != want or len(route) != self.n_layers:
            raise WireError(f"capture of shape {msg['shape']} with {len(route)} layers; the net takes "
                            f"{list(want)} through {self.n_layers}")
        header = FrameHeader(run=msg["run"], request=int(msg["request"]), source=self.uav_id, route=route,
                             layer=0, dtype=msg["dtype"], shape=tuple(msg["shape"]), length=len(image),
                             sender=self.uav_id, dest=route[0], capture_t=capture_t, ready_t=capture_t)
        header.check()
        self.custody.note(header.request, 0)
        if route[0] == self.uav_id:
            self.staging.to_compute(Job(header, image, 1, capture_t, []))
        else:
            self.radio.transmit(Transfer(header, image, capture_t, []))

    def on_chunk(self, attachment: bytes, payload: bytes, sender: int | None = None) -> None:
        """One activation chunk from a peer (unsealed: ``sender`` sealed it); a whole frame is queued
        for the compute thread."""
        job = self.receiver.on_chunk(attachment, payload, sender)
        if job is not None:
            self.custody.note(job.header.request, job.header.layer)
            self.staging.to_compute(job)

    def reroute(self, request: int, route: tuple[int, ...]) -> None:
        """The request goes on along ``route``; a held frame whose next hop changed is sent again."""
        if len(route) != self.n_layers:
            raise WireError(f"reroute of request {request}: {len(route)} layers, the net has {self.n_layers}")
        for layer, tr in self.custody.reroute(request, route):
            header = tr.header.chunk(0, route=route, dest=route[layer])
            # staged: under the virtual clock a resumed stage waits its turn in the swarm's order
            # of readiness like any other
            if route[layer] == self.uav_id:  # the next layers are this UAV's own now
                self.custody.drop(request, layer)
                self.staging.to_compute(Job(header, tr.data, layer + 1, tr.ready_t, tr.hops))
            else:
                self.staging.to_radio(Transfer(header, tr.data, tr.ready_t, tr.hops))

    def fail(self, h: FrameHeader, reason: str) -> None:
        """The request of ``h`` failed here: the coordinator hears why now, not at its timeout."""
        self.transport.send_up(encode_msg("failed", run=h.run, request=h.request, uav=self.uav_id,
                                          reason=reason))

    def stats(self) -> dict:
        # payloads the process's shared-memory pool had no room for: shared by the UAVs it hosts
        pool = getattr(self.transport, "pool", None)
        return {**self.counters.to_json(), "held_frames": self.custody.held_count(), "units": sorted(self.layers.units),
                "shm_fallbacks": getattr(pool, "fallbacks", 0)}
