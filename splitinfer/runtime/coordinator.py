"""The coordinator: starts (or waits for) the UAV workers, runs the time slots, measures.

Per slot t: the planner gets a :class:`~splitinfer.plan.SwarmState` (roster, positions chosen
for slot t-1, hot cells, the slot's requests) and returns a :class:`~splitinfer.plan.SlotPlan`;
:func:`splitinfer.plan.evaluate` gives every request's predicted latency (FIFO queueing, the one
cost model); workers learn the slot's positions and the layers to hold (refusing over-budget
sets); each request is injected at its arrival offset by sending the capturing UAV its image;
the slot ends when every request has completed or failed (bounded). Under the virtual clock the
requests are injected one after another in capture order and carry modeled times.

Every accepted request ends as a :class:`~splitinfer.runtime.records.RequestRecord`, completed
or failed with a reason.
"""
from __future__ import annotations

import queue
import secrets
import time
from dataclasses import dataclass, field
from typing import Any

from splitinfer.config import DEVICE_KINDS, Scenario
from splitinfer.errors import UserError
from splitinfer.runtime.records import RequestRecord, summarize
from splitinfer.wire import encode_msg, tensor_bytes


class Hooks:
    """Progress and observation hooks; the default does nothing (see runtime.progress)."""

    def phase(self, text: str) -> None: ...
    def worker(self, uav: int, state: str, detail: str = "") -> None: ...
    def slot(self, slot: int, n_slots: int, n_requests: int) -> None: ...
    def request(self, record: RequestRecord) -> None: ...
    def close(self) -> None: ...


@dataclass
class LaunchConfig:
    scenario: Scenario
    planner: str = "greedy"
    policy: str | None = None  # a trained policy for the learned planners (None: bundled)
    images_dir: str | None = None
    external: bool = False  # workers are started elsewhere (``splitinfer worker``) and join
    listen: str | None = None  # the hub endpoint; None: tcp/127.0.0.1 on a free port
    swarm: str = "swarm"
    join_timeout_s: float = 120.0
    slot_timeout_s: float | None = None  # None: derived from the slot's predictions
    worker_args: dict[int, tuple[str, ...]] = field(default_factory=dict)  # extra flags per UAV


@dataclass
class RunResult:
    config: dict
    records: list[RequestRecord]
    summary: dict

    def to_json(self) -> dict:
        return {"config": self.config, "requests": [r.to_json() for r in self.records], "summary": self.summary}


class Coordinator:
    def __init__(self, conf: LaunchConfig, hooks: Hooks | None = None) -> None:
        self.conf = conf
        self.s = conf.scenario
        self.hooks = hooks or Hooks()
        self.run_id = secrets.token_hex(6)
        self.records: dict[int, RequestRecord] = {}
        self.logits: dict[int, Any] = {}
        self.injected_at: dict[int, float] = {}
        self.hello: dict[int, dict] = {}
        self.configured: dict[int, dict] = {}
        self.slot_ready: dict[int, dict] = {}
        self.stats: dict[int, dict] = {}
        self.lost: set[int] = set()
        self.stopping = False

    # --- the run -------------------------------------------------------------------------------

    def run(self) -> RunResult:
        from devices.zconf import free_tcp_port
        from planner.base import make_planner
        from splitinfer.costs import net_profile
        from splitinfer.images import image_set
        from splitinfer.nets import unit_specs
        from splitinfer.runtime.swarm import Swarm
        from splitinfer.workload import make_workload

        s, conf = self.s, self.conf
        t0 = time.monotonic()
        self.kinds = s.device_kinds()
        # an unknown planner, or a policy that does not fit, fails before anything starts
        self.planner = make_planner(conf.planner, s, **({"policy": conf.policy} if conf.policy else {}))
        self._weights_msg()  # so does a missing weights file
        listen = conf.listen or f"tcp/127.0.0.1:{free_tcp_port()}"
        hub = _local_endpoint(listen)
        with Swarm(conf.swarm, listen, s.uavs) as swarm:
            self.swarm = swarm
            if not conf.external:
                for uav, kind in enumerate(self.kinds):
                    swarm.spawn(uav, kind.name, hub, conf.worker_args.get(uav, ()))
                    self.hooks.worker(uav, "starting", kind.name)
            # while the workers import torch: the net, its costs, the images and the workload
            self.hooks.phase("preparing the net, images and workload")
            self.profile = net_profile(s.net)
            self.images = image_set(s.net, s.seed, conf.images_dir)
            self.workload = make_workload(s, len(self.images))
            specs = unit_specs(s.net)
            self.hooks.phase(f"waiting for {s.uavs} UAV workers on {listen}"
                             + (" (start them with splitinfer worker)" if conf.external else ""))
            self._wait_hellos(t0 + conf.join_timeout_s)
            self._configure(specs, time.monotonic() + 60.0)
            startup_s = time.monotonic() - t0
            self.hooks.phase(f"swarm ready in {startup_s:.1f} s; running {s.slots} slots")
            run_start = time.monotonic()
            self._run_slots()
            run_s = time.monotonic() - run_start
            self.hooks.phase("stopping workers")
            self._stop_workers()
        self.hooks.phase("checking decisions against the unsplit model")
        self._check_reference()
        records = [self.records[k] for k in sorted(self.records)]
        for r in records:
            r.overruns = sum(h.get("overruns", 0) for h in r.hops if h.get("k") == "cpu")
        clock_label = "modeled" if s.clock == "virtual" else "measured"
        summary = summarize(records, clock_label, self.stats, time.monotonic() - t0, startup_s)
        summary["run_s"] = run_s
        summary["images"] = self.images.source
        summary["planner"] = conf.planner
        config = {"scenario": s.to_json(), "planner": conf.planner, "run_id": self.run_id,
                  "images": self.images.source, "hub": listen, "external_workers": conf.external,
                  "hot_cells": list(self.workload.hot_cells), "clock": s.clock, "figures": clock_label,
                  "workers": {str(u): {k: h.get(k) for k in ("device", "pid", "host", "memory_bytes")}
                              for u, h in sorted(self.hello.items())}}
        return RunResult(config, records, summary)

    # --- start-up ------------------------------------------------------------------------------

    def _wait_hellos(self, deadline: float) -> None:
        n = self.s.uavs
        self._pump_until(lambda: len(self.hello) >= n, deadline, startup=True)
        if len(self.hello) < n:
            missing = sorted(set(range(n)) - set(self.hello))
            raise UserError(f"UAV worker(s) {missing} did not join within {self.conf.join_timeout_s:.0f} s")
        for uav, h in sorted(self.hello.items()):
            expected = self.kinds[uav].name
            if h.get("device") != expected:
                raise UserError(f"UAV {uav} joined as {h.get('device')}, the scenario has it as {expected}")
        # control publishers must match before anything is put on them
        pending = set(range(n))
        while pending and time.monotonic() < deadline:
            pending = {u for u in pending if not self.swarm.matched(u)}
            if pending:
                self._pump(0.01)
        if pending:
            raise UserError(f"UAV worker(s) {sorted(pending)} never subscribed to their control key")

    def _weights_msg(self) -> dict:
        from pathlib import Path

        from splitinfer.nets import default_weights

        w = self.s.weights
        if w is None:
            path = default_weights(self.s.net)
            return {"mode": "bundled"} if path is not None and path.is_file() else {"mode": "seed"}
        if w == "seed":
            return {"mode": "seed"}
        path = Path(w).resolve()
        if not path.is_file():
            raise UserError(f"weights file not found: {w}")
        return {"mode": "file", "path": str(path)}

    def _configure(self, specs, deadline: float) -> None:
        import dataclasses

        s = self.s
        msg = encode_msg(
            "configure", run=self.run_id, net=s.net, seed=s.seed, weights=self._weights_msg(), clock=s.clock,
            specs=[sp.to_json() for sp in specs], mults={str(l.index): l.mults for l in self.profile.layers},
            weight_bytes={str(l.index): l.weight_bytes for l in self.profile.layers},
            in_shapes={str(l.index): list(self.profile.input_shape if l.index == 1 else
                                          self.profile.layers[l.index - 2].out_shape) for l in self.profile.layers},
            channel=dataclasses.asdict(s.channel), grid=dataclasses.asdict(s.grid), roster=list(range(s.uavs)),
            match_timeout_s=20.0,
        )
        for uav in range(s.uavs):
            self.swarm.send(uav, msg)
        self._pump_until(lambda: len(self.configured) >= s.uavs, deadline)
        bad = {u: c for u, c in self.configured.items() if not c.get("ok")}
        reasons = [c["reason"] for c in bad.values() if c.get("reason")]
        if reasons:
            raise UserError(reasons[0])
        if len(self.configured) < s.uavs or bad:
            missing = sorted(set(range(s.uavs)) - set(self.configured))
            raise UserError(f"swarm did not form: UAVs {missing or sorted(bad)} could not reach every peer"
                            + (f" ({next(iter(bad.values())).get('unmatched', [])[:2]})" if bad else ""))
        for uav in range(s.uavs):
            self.hooks.worker(uav, "ready")

    # --- slots ---------------------------------------------------------------------------------

    def _run_slots(self) -> None:
        from splitinfer.plan import SwarmState, UavState, evaluate

        s = self.s
        positions = dict(self.workload.start_cells)
        virtual_t = 0.0
        for t in range(s.slots):
            reqs = self.workload.slot_requests(t)
            self.hooks.slot(t, s.slots, len(reqs))
            uavs = tuple(UavState(u, DEVICE_KINDS[self.kinds[u].name], positions[u]) for u in range(s.uavs))
            state = SwarmState(s, self.profile, t, uavs, tuple(self.workload.hot_cells), reqs)
            plan = self.planner.plan(state)
            cost = evaluate(state, plan)
            if set(cost.requests) != {r.request_id for r in reqs}:
                raise UserError(f"planner {self.conf.planner} gave an unusable plan for slot {t}: "
                                f"{'; '.join(cost.violations[:2])}")
            labels = self.images.labels
            for r in reqs:
                c = cost.requests[r.request_id]
                self.records[r.request_id] = RequestRecord(
                    id=r.request_id, slot=t, source=r.source, image=r.image,
                    route=list(plan.routes[r.request_id]), positions=dict(plan.positions),
                    predicted_s=c.predicted_s, isolated_s=c.isolated_s, predicted_bytes=c.shared_bytes,
                    label=labels[r.image] if labels else None)
            refused = self._enter_slot(t, plan, reqs)
            runnable = []
            for r in reqs:
                rec = self.records[r.request_id]
                blocked = [u for u in dict.fromkeys([r.source, *rec.route]) if u in refused or u in self.lost]
                if blocked:
                    u = blocked[0]
                    self._fail(rec, refused.get(u, f"UAV {u} left the swarm"))
                else:
                    runnable.append(r)
            if s.clock == "virtual":
                virtual_t = self._inject_virtual(runnable, virtual_t)
                virtual_t = max(virtual_t, 0.0)
            else:
                self._inject_real(runnable, t)
            positions = dict(plan.positions)

    def _enter_slot(self, t: int, plan, reqs) -> dict[int, str]:
        hold: dict[int, set[int]] = {u: set() for u in range(self.s.uavs)}
        for r in reqs:
            for j, u in enumerate(plan.routes[r.request_id], start=1):
                hold[u].add(j)
        self.slot_ready = {}
        live = [u for u in range(self.s.uavs) if u not in self.lost]
        for u in live:
            self.swarm.send(u, encode_msg("slot", slot=t, positions={str(k): v for k, v in plan.positions.items()},
                                          hold=sorted(hold[u])))
        self._pump_until(lambda: all(u in self.slot_ready for u in live if u not in self.lost),
                         time.monotonic() + 120.0)
        refused = {}
        for u in live:
            ready = self.slot_ready.get(u)
            if ready is None:
                refused[u] = f"UAV {u} did not confirm slot {t}"
            elif not ready.get("ok"):
                refused[u] = ready.get("reason", f"UAV {u} refused slot {t}")
            else:
                self.hooks.worker(u, "ready", f"holds {ready.get('hold')}")
        for u, why in refused.items():
            self.hooks.worker(u, "refused", why)
        return refused

    def _capture(self, rec: RequestRecord, capture_t: float | None = None) -> None:
        dtype, shape, data = tensor_bytes(self.images.images[rec.image])
        self.injected_at[rec.id] = time.monotonic()
        self.swarm.send(rec.source, encode_msg("capture", run=self.run_id, request=rec.id, route=rec.route,
                                               dtype=dtype, shape=list(shape), capture_t=capture_t), data)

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

    # --- events --------------------------------------------------------------------------------

    def _pump_until(self, cond, deadline: float, startup: bool = False) -> None:
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self._pump(min(left, 0.1), startup)

    def _pump(self, timeout: float, startup: bool = False) -> None:
        try:
            ev = self.swarm.events.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            ev = None
        if ev is not None:
            self._handle(ev)
        for uav, rc in self.swarm.exited().items():
            if uav not in self.lost and not self.stopping:
                self.lost.add(uav)
                tail = self.swarm.log_tail(uav)
                if startup or uav not in self.configured:
                    raise UserError(f"UAV worker {uav} exited with status {rc} during start-up"
                                    + (f": {tail}" if tail else ""))
                self._worker_lost(uav, f"UAV {uav} worker exited with status {rc}")

    def _handle(self, ev) -> None:
        if ev.kind == "alive":
            self.hooks.worker(ev.uav, "alive")
            return
        if ev.kind == "gone":
            if not self.stopping and ev.uav in self.hello:
                self.lost.add(ev.uav)
                self._worker_lost(ev.uav, f"UAV {ev.uav} left the swarm (liveliness lost)")
            return
        msg = ev.msg
        kind = msg["type"]
        if "run" in msg and msg["run"] != self.run_id:
            return  # a stale message from an earlier run
        if kind == "hello":
            self.hello[ev.uav] = msg
            self.hooks.worker(ev.uav, "alive", f"pid {msg.get('pid')} on {msg.get('host')}")
        elif kind == "configured":
            self.configured[ev.uav] = msg
        elif kind == "slot_ready":
            self.slot_ready[ev.uav] = msg
        elif kind == "result":
            self._result(msg, ev.payload)
        elif kind == "failed":
            rec = self.records.get(msg["request"])
            if rec is not None and rec.status == "pending":
                self._fail(rec, msg.get("reason", "failed"))
        elif kind == "bye":
            self.stats[ev.uav] = msg.get("stats", {})
            self.hooks.worker(ev.uav, "stopped")
        elif kind == "error":
            self.hooks.phase(f"UAV {ev.uav}: {msg.get('reason')}")

    def _result(self, msg: dict, payload: bytes) -> None:
        from splitinfer.wire import bytes_tensor

        rec = self.records.get(msg["request"])
        if rec is None or rec.status != "pending":
            return
        rec.status = "completed"
        rec.measured_s = float(msg["decision_t"]) - float(msg["capture_t"])
        sent_at = self.injected_at.get(rec.id)
        rec.e2e_s = (time.monotonic() - sent_at) if sent_at is not None and self.s.clock != "virtual" else None
        rec.hops = list(msg.get("hops", []))
        txs = [h for h in rec.hops if h.get("k") == "tx"]
        rec.bytes_sent = [int(h.get("bytes_sent", 0)) for h in txs]
        rec.bytes_received = [int(h.get("bytes_received", 0)) for h in txs]
        rec.decided = int(msg["decided"])
        self.logits[rec.id] = bytes_tensor(msg["dtype"], tuple(msg["shape"]), payload)
        self.hooks.request(rec)

    def _fail(self, rec: RequestRecord, reason: str) -> None:
        rec.status = "failed"
        rec.reason = reason
        self.hooks.request(rec)

    def _worker_lost(self, uav: int, reason: str) -> None:
        self.hooks.worker(uav, "gone", reason)
        for rec in self.records.values():
            if rec.status == "pending" and (uav == rec.source or uav in rec.route):
                self._fail(rec, reason)

    # --- the end -------------------------------------------------------------------------------

    def _stop_workers(self) -> None:
        self.stopping = True
        live = [u for u in range(self.s.uavs) if u not in self.lost and u in self.hello]
        for u in live:
            try:
                self.swarm.send(u, encode_msg("stop", run=self.run_id))
            except Exception:
                pass
        self._pump_until(lambda: all(u in self.stats for u in live), time.monotonic() + 5.0)
        self.swarm.stop_processes()

    def _check_reference(self) -> None:
        """Each completed request's logits against the unsplit model's, bitwise."""
        import torch

        from splitinfer.nets import build_split_net

        done = [r for r in self.records.values() if r.status == "completed"]
        if not done:
            return
        weights = self.s.weights
        net = build_split_net(self.s.net, self.s.seed, weights)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the workers' setting, so the same kernels run
        try:
            cache: dict[int, torch.Tensor] = {}
            with torch.inference_mode():
                for r in done:
                    if r.image not in cache:
                        cache[r.image] = net.reference(self.images.images[r.image])
                    r.matches_reference = bool(torch.equal(cache[r.image], self.logits[r.id]))
        finally:
            torch.set_num_threads(threads)


def _local_endpoint(listen: str) -> str:
    """Where workers on this host connect for a hub listening on ``listen``."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def run_launch(conf: LaunchConfig, hooks: Hooks | None = None) -> RunResult:
    return Coordinator(conf, hooks).run()
