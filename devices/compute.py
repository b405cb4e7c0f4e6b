"""A UAV's compute: real torch layers, throttled to the device's e_i multiplications per second.

One compute thread serves *jobs* (a request's run of consecutive layers on this UAV) from the
UAV's compute queue (:class:`devices.staging.Staging`) in order of readiness, each run to
completion; every layer is computed for real with torch, then the thread waits until the job's
modeled end, sum c_j / e_i after it started; a layer whose real compute took longer than
c_j / e_i is an *overrun* (counted, and the timeline slips).

:class:`Compute` owns the compute thread's work (:meth:`Compute.serve`; the UAV starts the
thread), the time the compute is free again, the layers' multiplications c_j and input shapes,
and the jobs already run (a second copy is dropped). It runs the layers :class:`devices.layers.Layers` holds, follows a request's route and notes its
progress in :class:`devices.custody.Custody`, and sends what a job makes: an activation to the
``transmit`` it was given (the radio's), a decision and the acknowledgement of the frame it
served through the transport, a failure to ``fail``.
"""
from __future__ import annotations

import threading
import time
import traceback
from typing import Any, Callable

from devices.counters import Counters
from devices.custody import Custody
from devices.layers import Layers
from devices.queues import Job, Task, Transfer
from devices.staging import Staging
from splitinfer.core.config import DeviceKind
from splitinfer.core.latency import compute_s
from splitinfer.core.messages import encode_msg
from splitinfer.core.wire import FrameHeader, WireError, bytes_tensor, hop_records, tensor_bytes

#: how many (request, first layer, route) keys of jobs run a UAV remembers to drop a second copy
RAN_KEPT = 4096


def prime_torch() -> None:
    """Pay torch's one-time set-up (meta build, first conv / linear) before the first job.

    The fork server runs it once before forking (with one thread, so no pool thread starts);
    in a forked worker it then costs milliseconds."""
    import torch
    from torch import nn

    from splitinfer.core.split_net import materialize

    for module, shape in ((nn.Conv2d(3, 4, 3, device="meta"), (1, 3, 8, 8)), (nn.Linear(8, 4, device="meta"), (1, 8))):
        m = materialize(module)
        with torch.inference_mode():
            nn.Sequential(m, nn.ReLU(), *( [nn.MaxPool2d(2)] if len(shape) == 4 else [])).eval()(torch.zeros(shape))


class Compute:
    """The compute thread: warm-up, jobs, and the decision at a request's last layer."""

    def __init__(self, uav_id: int, kind: DeviceKind, counters: Counters, layers: Layers, custody: Custody,
                 staging: Staging, transport, transmit: Callable[[Transfer], None],
                 fail: Callable[[FrameHeader, str], None], log: Callable[[str], None]) -> None:
        self.uav_id = uav_id
        self.kind = kind
        self.counters = counters
        self.layers = layers
        self.custody = custody
        self.staging = staging  # its compute queue is this thread's; a job rerouted away goes to_radio
        self.queue = staging.compute
        self.transport = transport  # send_ctl (acks), send_up (decisions)
        self.transmit = transmit  # where a finished activation goes
        self.fail = fail
        self.log = log
        self.clock = None  # set by the UAV with every part's
        self.mults: dict[int, float] = {}  # c_j
        self.in_shapes: dict[int, tuple[int, ...]] = {}  # layer j's input shape, batch 1 left out
        self._free_at = 0.0
        self._ran: dict[tuple, None] = {}  # (request, first layer, route) of the jobs run, the latest RAN_KEPT

    def configure(self, mults: dict[int, float], in_shapes: dict[int, tuple[int, ...]]) -> None:
        """A new net (a configure): its layers' costs and shapes; no job of before counts as run."""
        self.mults = mults
        self.in_shapes = in_shapes
        self._ran.clear()

    def reset_timeline(self) -> None:
        """The emulated timeline starts again: the compute is free from t = 0."""
        self._free_at = 0.0

    def warm_up(self, units: dict[int, Any], timeout_s: float = 30.0) -> None:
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
            self.queue.put(float("-inf"), Task(passes, done))
            done.wait(timeout_s)

    def serve(self) -> None:
        """The compute thread: jobs and warm-ups in order of readiness, until the queue closes."""
        while True:
            job = self.queue.get()
            if job is None:
                return
            if isinstance(job, Task):
                job.run()
                continue
            try:
                self.run_job(job)
            except Exception as exc:  # a failing layer fails its request, never the worker
                self.log(traceback.format_exc())
                self.fail(job.header, f"UAV {self.uav_id} failed computing: {type(exc).__name__}: {exc}")
            finally:
                self._ack(job)

    def _ack(self, job: Job) -> None:
        """Tell the sender of the job's frame that it was served here: it drops the copy it held
        for a resend. Once per job: after its output left (off both hops' paths), before its
        decision (so every sender has its ack before the run can end), or when it ends otherwise."""
        if not job.ack:
            return
        job.ack = False
        h = job.header
        try:
            self.transport.send_ctl(h.sender, encode_msg("ack", run=h.run, request=h.request, layer=h.layer,
                                                         uav=self.uav_id))
        except Exception as exc:  # the sender keeps its copy; nothing else depends on it
            self.log(f"ack to UAV {h.sender} not sent: {type(exc).__name__}: {exc}")

    def _first_run(self, key: tuple) -> bool:
        """False for a second job of one request from one layer on one route: after a reroute two
        living UAVs may both resume a request (the sender still held the frame its next hop had
        already queued, and each sends it on to the new UAV), and only the first copy runs."""
        if key in self._ran:
            self.counters.duplicate_jobs += 1
            return False
        self._ran[key] = None
        if len(self._ran) > RAN_KEPT:
            del self._ran[next(iter(self._ran))]
        return True

    def run_job(self, job: Job) -> None:
        """One job: the run of this UAV's layers from ``job.first``, then its output on its way."""
        import torch

        h = job.header
        route = self.custody.route_of(h)
        layers = []
        j = job.first
        while j <= len(route) and route[j - 1] == self.uav_id:
            layers.append(j)
            j += 1
        if not layers:
            owner = route[job.first - 1] if job.first <= len(route) else None
            if route != h.route and owner is not None:
                # rerouted away while it waited here (its layers went to a living UAV that is not
                # this one): the activation goes on to its new UAV, as a transfer in readiness order
                out = h.chunk(0, route=route, dest=owner, sender=self.uav_id)
                self.staging.to_radio(Transfer(out, job.data, job.ready_t, job.hops))
                return
            raise WireError(f"request {h.request}: layer {job.first} is not routed to UAV {self.uav_id}")
        if not self._first_run((h.request, job.first, tuple(route))):
            return
        missing = [j for j in layers if j not in self.layers.units]
        if missing:
            self.fail(h, f"UAV {self.uav_id} does not hold layer(s) {missing}")
            return
        x = bytes_tensor(h.dtype, h.shape, job.data)
        e = self.kind.mults_per_s
        clock = self.clock
        begun = clock.now()  # when the host really got to it (emulated seconds)
        start = clock.begin(max(job.ready_t, self._free_at))
        # The job (this UAV's run of consecutive layers) is due sum c_j / e after it started, as
        # in the model (the same expression as splitinfer.core.latency.stages); nothing observes the
        # boundaries inside it, so it waits once, at its end.
        deadline = start + compute_s(sum(self.mults[j] for j in layers), e)
        overruns, overrun_s, real_total = 0, 0.0, 0.0
        with torch.inference_mode():
            for j in layers:
                modeled = compute_s(self.mults[j], e)
                r0 = time.perf_counter()
                x = self.layers.units[j](x)
                real = clock.host_s(time.perf_counter() - r0)
                real_total += real
                if real > modeled:  # the host is slower than the emulated device on this layer
                    overruns += 1
                    overrun_s += real - modeled
        t, late = clock.finish(deadline)
        self.counters.late_jobs += late
        self._free_at = t
        # Host lag this job's start absorbed: the host began it after the emulated timeline did,
        # and after its input really arrived (a late arrival is its transfer's lag, not this one's).
        lag = 0.0
        if clock.paced and not clock.virtual:
            arrived = job.hops[-1].get("arrived", job.ready_t) if job.hops and job.hops[-1].get("k") == "tx" \
                else job.ready_t
            lag = max(0.0, begun - max(start, arrived))
        c = self.counters
        c.jobs += 1
        c.layers += len(layers)
        c.overruns += overruns
        c.overrun_s += overrun_s
        hops = job.hops + [{"k": "cpu", "uav": self.uav_id, "layers": layers, "start": start, "end": t,
                            "begun": begun, "lag_s": lag, "late": bool(late), "real_s": real_total,
                            "overruns": overruns}]
        last = layers[-1]
        if last == len(route):
            self._ack(job)
            self._decide(h, x, t, hops)
            self.custody.done(h.request)
            return
        self.custody.note(h.request, last)
        dtype, shape, data = tensor_bytes(x)
        out = FrameHeader(run=h.run, request=h.request, source=h.source, route=route, layer=last,
                          dtype=dtype, shape=shape, length=len(data), sender=self.uav_id,
                          dest=route[last], capture_t=h.capture_t)
        self.transmit(Transfer(out, data, t, hops))
        self._ack(job)

    def _decide(self, h: FrameHeader, logits, end_t: float, hops: list) -> None:
        decision_t = self.clock.now() if not self.clock.virtual else end_t
        dtype, shape, data = tensor_bytes(logits)
        self.transport.send_up(encode_msg(
            "result", run=h.run, request=h.request, uav=self.uav_id, capture_t=h.capture_t,
            decision_t=decision_t, decided=int(logits.argmax()), dtype=dtype, shape=list(shape), hops=hop_records(hops),
        ), data)
