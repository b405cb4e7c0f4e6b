"""One emulated UAV: its layers, its throttled compute, its paced radio, glued into one object.

The object behaves exactly like the discrete-event model in :mod:`splitinfer.core.latency`:

- compute (:mod:`devices.compute`): one thread serves a request's run of consecutive layers
  in order of readiness, computed for real with torch and throttled to c_j / e_i;
- radio (:mod:`devices.radio`): one thread sends transfers in order of readiness, paced at
  8 K / rho, and arriving chunks are reassembled;
- queues (:mod:`devices.queues`): both threads are fed by a ready-ordered queue;
- a worker holds only the layers the current slot's plan gives it and refuses a set whose
  weights exceed its memory budget (here, with the control messages and life cycle).

Nothing here knows Zenoh: the object talks through a *transport* (``send_chunk``,
``send_ctl``, ``send_up``), so several UAVs could later share one process, each still
throttled, paced and failing on its own.

Why one module of over 300 lines: it is the glue that remains after compute, radio and queues
moved out; what is left is the UAV's life cycle (configure, slot, capture, reroute, stop) and its
counters, which share one lock and one state.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol

from devices.compute import Compute
from devices.memory import process_memory, tensor_bytes_held
from devices.queues import Job, ReadyQueue, Transfer
from devices.radio import Radio
from splitinfer.core.caps import held_weight_bytes
from splitinfer.core.channel import Channel, Grid, rate_table_bps
from splitinfer.core.config import DeviceKind
from splitinfer.core.wire import FrameHeader, Inbox, WireError, encode_msg

#: Frames open at once on one UAV, and their bytes in multiples of the net's largest activation.
INBOX_FRAMES, INBOX_ACTIVATIONS = 32, 8


class Transport(Protocol):
    def send_chunk(self, dest: int, header: bytes, payload: bytes | memoryview) -> None: ...
    def send_ctl(self, dest: int, message: bytes, payload: bytes | None = None) -> None: ...
    def send_up(self, message: bytes, payload: bytes | None = None) -> None: ...


@dataclass
class Counters:
    jobs: int = 0
    layers: int = 0
    overruns: int = 0
    overrun_s: float = 0.0
    late_jobs: int = 0
    late_transfers: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    rejected_frames: int = 0
    stale_frames: int = 0
    duplicate_jobs: int = 0  # a second copy of a rerouted request's stage, dropped (see Compute._first_run)
    paced_s: float = 0.0  # seconds the radio waited to release chunks at rho (0 when the kernel shapes)

    def to_json(self) -> dict:
        return dict(self.__dict__)


class Uav(Compute, Radio):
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
        self.held: dict[tuple[int, int], Transfer] = {}  # (request, layer) -> the frame, until acked
        self._held_lock = threading.Lock()
        # request -> the latest paper layer whose output (0: the image) this UAV has, queued,
        # computing, sending or held; what it answers when the coordinator locates a request
        self.progress: dict[int, int] = {}
        self.reroutes: dict[int, tuple[int, ...]] = {}  # request -> its route after a UAV was lost
        self.ran: dict[tuple, None] = {}  # (request, first layer, route) of the jobs run, the latest RAN_KEPT
        self.inbox: Inbox | None = None  # made at configure, when the net's shapes are known
        self.rejections = None  # the process's splitinfer.core.auth.Rejections, set by the worker
        self._cpu = ReadyQueue()
        self._radio = ReadyQueue()
        self._tx_lock = threading.Lock()  # one transfer at a time: the radio thread's, or an inline one
        self._cpu_free = 0.0
        self._tx_free = 0.0
        self._threads: list[threading.Thread] = []
        self._parked: dict[int, tuple[ReadyQueue, float, Any]] = {}  # virtual clock: request -> its next stage
        self._parked_lock = threading.Lock()
        self.clock = None
        self.radio_mode = "app"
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
                if self.held.pop((msg["request"], msg["layer"]), None) is not None:
                    if self.progress.get(msg["request"]) == msg["layer"]:
                        del self.progress[msg["request"]]  # the next hop has it now
        elif kind == "locate":
            with self._held_lock:
                has = {str(r): self.progress[r] for r in msg["requests"] if r in self.progress}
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
            self._release(int(msg["request"]))
        else:
            raise WireError(f"unknown control message {kind!r}")

    def configure(self, msg: dict) -> None:
        import torch

        from splitinfer.core.config import ChannelConfig, GridConfig
        from splitinfer.core.nets import UnitSpec, default_weights, read_state_dict

        # a configure is also the reset between sessions: nothing of an earlier run survives it
        self.run = msg["run"]
        self._cpu.clear()
        with self._parked_lock:
            self._parked.clear()
        self._radio.clear()
        with self._held_lock:
            self.held.clear()
        self.net = msg["net"]
        self.seed = int(msg["seed"])
        self.specs = {s["index"]: UnitSpec.from_json(s) for s in msg["specs"]}
        self.mults = {int(j): float(c) for j, c in msg["mults"].items()}
        self.in_shapes = {int(j): tuple(int(d) for d in v) for j, v in msg["in_shapes"].items()}
        self.n_layers = len(self.specs)
        # frame for layer L (L's output; 0: the image) has the next layer's input shape, batch 1
        shapes = {j - 1: (1, *shape) for j, shape in self.in_shapes.items()}
        largest = max(4 * math.prod(sh) for sh in shapes.values())
        self.inbox = Inbox(shapes.get, INBOX_FRAMES, INBOX_ACTIVATIONS * largest)
        reserve = getattr(self.transport, "reserve", None)
        if reserve is not None:  # a transport with a shared-memory pool: sized for this net's frames
            reserve(largest)
        self.clock_name = msg["clock"]
        from devices.clock import make_clock

        self.clock = make_clock(self.clock_name, float(msg.get("dilation", 1.0)))
        # "app": the radio releases chunks at rho; "tc": the kernel shapes the link, frames go out at once
        self.radio_mode = msg.get("radio", "app")
        if self.radio_mode not in ("app", "tc"):
            raise WireError(f"configure: unknown radio {self.radio_mode!r}")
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
        with self._held_lock:  # a worker configured again (it rejoined) starts clean
            self.held.clear()
            self.progress.clear()
        self.reroutes.clear()
        self.ran.clear()
        self._param_bytes = {int(j): int(b) for j, b in msg["weight_bytes"].items()}  # m_j, from the cost model
        self.memory_mode = msg["memory_mode"]
        self._cpu_free = self._tx_free = 0.0
        with torch.no_grad():  # not set_grad_enabled(False): that would stay set in the caller's thread
            self._prime()
        import gc

        gc.collect()
        gc.freeze()  # start-up objects never need scanning again: fewer, shorter GC pauses mid-job

    def enter_slot(self, msg: dict) -> None:
        """New positions and the layers to hold for this slot: load, keep, drop, or refuse."""
        from splitinfer.core.nets import build_unit

        self.cells = {int(u): int(c) for u, c in msg["positions"].items()}
        table = rate_table_bps(self.channel, self.grid, self.cells)
        self.rates = {k: r for (i, k), r in table.items() if i == self.uav_id}
        hold = sorted(int(j) for j in msg["hold"])
        uses = [int(j) for j in msg["uses"]]  # one entry per request's layer
        need = held_weight_bytes(self._param_bytes, uses, self.memory_mode)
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
        # what the process really holds, beside the cost model's m_j: the same refusal applies
        real = tensor_bytes_held([*self.units.values(), *fresh.values()])
        reply.update(real_weight_bytes=real, budget_bytes=self.memory_bytes)
        if real > self.memory_bytes:
            self.units = {}
            del fresh
            reason = (f"UAV {self.uav_id} ({self.kind.name}) refuses layers {hold}: the weight tensors it "
                      f"would hold take {real:,} bytes, over its memory budget of {self.memory_bytes:,} bytes")
            self.log(reason)
            self.transport.send_up(encode_msg("slot_ready", ok=False, reason=reason, **reply, **process_memory()))
            return
        self._warm_up(fresh)
        self.units.update(fresh)
        self._cpu_free = self._tx_free = 0.0
        self.transport.send_up(encode_msg("slot_ready", ok=True, load_s=time.perf_counter() - t0, fresh=sorted(fresh),
                                          **reply, **process_memory()))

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
        self._note(header.request, 0)
        if route[0] == self.uav_id:
            self._enqueue(self._cpu, capture_t, Job(header, image, 1, capture_t, []))
        else:
            self._transmit(Transfer(header, image, capture_t, []))

    def _enqueue(self, q: ReadyQueue, ready_t: float, item: Job | Transfer) -> None:
        """A request's next stage, ready at ``ready_t``: queued here at once, or, under the
        virtual clock, parked until the coordinator releases it.

        Nothing is slept under the virtual clock, so a worker cannot tell whether a stage with an
        earlier modeled time is still on its way from another UAV; the coordinator, which hears
        of every ready stage, releases them one at a time in the swarm's order of readiness
        (ties: capture order), the order :func:`splitinfer.core.latency.simulate` serves in."""
        if not self.clock.virtual:
            q.put(ready_t, item)
            return
        rid = item.header.request
        with self._parked_lock:
            self._parked[rid] = (q, ready_t, item)
        self.transport.send_up(encode_msg("ready", run=item.header.run, request=rid, uav=self.uav_id,
                                          ready_t=ready_t))

    def _release(self, request: int) -> None:
        with self._parked_lock:
            parked = self._parked.pop(request, None)
        if parked is None:
            raise WireError(f"UAV {self.uav_id} holds no stage of request {request}")
        q, ready_t, item = parked
        q.put(ready_t, item)

    def route_of(self, h: FrameHeader) -> tuple[int, ...]:
        return self.reroutes.get(h.request, h.route)

    def reroute(self, request: int, route: tuple[int, ...]) -> None:
        """The request goes on along ``route``; a held frame whose next hop changed is sent again."""
        if len(route) != self.n_layers:
            raise WireError(f"reroute of request {request}: {len(route)} layers, the net has {self.n_layers}")
        self.reroutes[request] = route
        with self._held_lock:
            again = [(layer, tr) for (r, layer), tr in self.held.items() if r == request and route[layer] != tr.header.dest]
        for layer, tr in again:
            header = tr.header.chunk(0, route=route, dest=route[layer])
            # through _enqueue: under the virtual clock a resumed stage waits its turn in the
            # swarm's order of readiness like any other
            if route[layer] == self.uav_id:  # the next layers are this UAV's own now
                with self._held_lock:
                    self.held.pop((request, layer), None)
                self._enqueue(self._cpu, tr.ready_t, Job(header, tr.data, layer + 1, tr.ready_t, tr.hops))
            else:
                self._enqueue(self._radio, tr.ready_t, Transfer(header, tr.data, tr.ready_t, tr.hops))

    def _note(self, request: int, layer: int) -> None:
        with self._held_lock:
            if layer >= self.progress.get(request, -1):
                self.progress[request] = layer

    def _done(self, request: int) -> None:
        with self._held_lock:
            self.progress.pop(request, None)

    def _fail(self, h: FrameHeader, reason: str) -> None:
        self.transport.send_up(encode_msg("failed", run=h.run, request=h.request, uav=self.uav_id,
                                          reason=reason))

    def stats(self) -> dict:
        with self._held_lock:
            held = len(self.held)
        # payloads the process's shared-memory pool had no room for: shared by the UAVs it hosts
        pool = getattr(self.transport, "pool", None)
        return {**self.counters.to_json(), "held_frames": held, "units": sorted(self.units),
                "shm_fallbacks": getattr(pool, "fallbacks", 0)}
