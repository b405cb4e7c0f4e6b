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

The jobs live in their own modules, each a part of :class:`Coordinator`: the start-up handshake
(:mod:`~splitinfer.runtime.handshake`), the slot loop (:mod:`~splitinfer.runtime.slots`), one
injector per clock (:mod:`~splitinfer.runtime.injectors`), the message handlers
(:mod:`~splitinfer.runtime.handlers`) and the reference check (:mod:`~splitinfer.runtime.reference`).
"""
from __future__ import annotations

import secrets
import time
from dataclasses import dataclass, field
from typing import Any

from splitinfer.config import Scenario
from splitinfer.runtime.handlers import Handlers
from splitinfer.runtime.handshake import Handshake
from splitinfer.runtime.hooks import Hooks
from splitinfer.runtime.injectors import Injectors
from splitinfer.runtime.records import RequestRecord, summarize
from splitinfer.runtime.reference import check_reference
from splitinfer.runtime.slots import SlotLoop
from splitinfer.secret import resolve as resolve_secret

__all__ = ["Coordinator", "Hooks", "LaunchConfig", "RunResult", "run_launch"]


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
    secret: bytes | None = field(default=None, repr=False)  # None: $SPLITINFER_SECRET, or made up here
    lease_s: float = 2.0  # a worker frozen this long is dropped from the roster


@dataclass
class RunResult:
    config: dict
    records: list[RequestRecord]
    summary: dict

    def to_json(self) -> dict:
        return {"config": self.config, "requests": [r.to_json() for r in self.records], "summary": self.summary}


class Coordinator(Handshake, SlotLoop, Injectors, Handlers):
    """One launch: the glue of the handshake, slot loop, injectors and handlers."""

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
        key = conf.secret if conf.secret is not None else resolve_secret(None, generate=not conf.external)
        with Swarm(conf.swarm, listen, s.uavs, key, self.run_id, conf.lease_s) as swarm:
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
        check_reference(self.s, self.records.values(), self.images.images, self.logits)
        records = [self.records[k] for k in sorted(self.records)]
        for r in records:
            r.overruns = sum(h.get("overruns", 0) for h in r.hops if h.get("k") == "cpu")
        clock_label = "modeled" if s.clock == "virtual" else "measured"
        summary = summarize(records, clock_label, self.stats, time.monotonic() - t0, startup_s)
        summary["run_s"] = run_s
        summary["images"] = self.images.source
        summary["planner"] = conf.planner
        summary["rejected"] = self._rejections()
        config = {"scenario": s.to_json(), "planner": conf.planner, "run_id": self.run_id,
                  "images": self.images.source, "hub": listen, "external_workers": conf.external,
                  "hot_cells": list(self.workload.hot_cells), "clock": s.clock, "figures": clock_label,
                  "workers": {str(u): {k: h.get(k) for k in ("device", "pid", "host", "memory_bytes")}
                              for u, h in sorted(self.hello.items())}}
        return RunResult(config, records, summary)


def _local_endpoint(listen: str) -> str:
    """Where workers on this host connect for a hub listening on ``listen``."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def run_launch(conf: LaunchConfig, hooks: Hooks | None = None) -> RunResult:
    return Coordinator(conf, hooks).run()
