"""The coordinator: starts (or waits for) the UAV workers, runs the time slots, measures.

Per slot t: the planner gets a :class:`~splitinfer.core.plan.SwarmState` (roster, positions chosen
for slot t-1, hot cells, the slot's requests) and returns a :class:`~splitinfer.core.plan.SlotPlan`;
:func:`splitinfer.core.plan.evaluate` gives every request's predicted latency (FIFO queueing, the one
cost model); workers learn the slot's positions and the layers to hold (refusing over-budget
sets); each request is injected at its arrival offset by sending the capturing UAV its image;
the slot ends when every request has completed or failed (bounded). Under the virtual clock the
requests are injected one after another in capture order and carry modeled times.

Every accepted request ends as a :class:`~splitinfer.runtime.records.RequestRecord`, completed
or failed with a reason.

The jobs live in their own modules, each a part of :class:`Coordinator`: the start-up handshake
(:mod:`~splitinfer.runtime.handshake`), the slot loop (:mod:`~splitinfer.runtime.slots`), its
online twin for requests not known ahead (:mod:`~splitinfer.runtime.online`), one injector per
clock (:mod:`~splitinfer.runtime.injectors`), the message handlers
(:mod:`~splitinfer.runtime.handlers`) and the reference check (:mod:`~splitinfer.runtime.reference`).

Why one module of over 300 lines: it holds the coordinator's life cycle (open, session, close)
and the state every part shares; each job already lives in the module named above.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError
from splitinfer.runtime.assets import NetAssets, weights_msg
from splitinfer.runtime.failures import Failures
from splitinfer.runtime.faults import FaultPlan
from splitinfer.runtime.dilation import AutoDilation
from splitinfer.runtime.handlers import Handlers
from splitinfer.runtime.handshake import Handshake
from splitinfer.runtime.hooks import Hooks
from splitinfer.runtime.hosts import HostsConfig
from splitinfer.runtime.injectors import Injectors
from splitinfer.runtime.online import OnlineSlots
from splitinfer.runtime.prechecks import check_before_start
from splitinfer.runtime.pump import EventPump
from splitinfer.runtime.records import RequestRecord, summarize
from splitinfer.runtime.session import SessionRecords
from splitinfer.runtime.slots import SlotLoop
from splitinfer.core.secret import resolve as resolve_secret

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
    start_method: str = "fork"  # "fork": from a fork server that imported torch once; "spawn": fresh interpreters
    uavs_per_process: int | None = None  # None: decided from the cores and memory (devices.grouping.plan_groups)
    secret: bytes | None = field(default=None, repr=False)  # None: $SPLITINFER_SECRET, or made up here
    lease_s: float = 2.0  # a worker frozen this long is dropped from the roster
    faults: list = field(default_factory=list)  # splitinfer.runtime.faults.Fault, from --fault
    backend: str = "emulated"  # "emulated": throttled compute, paced radio; "native": neither
    time_dilation: float | str = "auto"  # F >= 1, or "auto" (see splitinfer.runtime.dilation)
    hosts: HostsConfig = field(default_factory=HostsConfig)  # where workers run, what shapes their links


@dataclass
class RunResult:
    config: dict
    records: list[RequestRecord]
    summary: dict
    slots: list = field(default_factory=list)  # (SwarmState, SlotPlan) per slot, as planned
    slot_ready: list = field(default_factory=list)  # per slot: each UAV's held and freshly loaded layers

    def to_json(self) -> dict:
        return {"config": self.config, "requests": [r.to_json() for r in self.records], "summary": self.summary}


class Coordinator(Handshake, SlotLoop, OnlineSlots, Injectors, Handlers, Failures, AutoDilation):
    """The glue of the handshake, slot loop, injectors, handlers and failure handling.

    A launch is :meth:`run`: :meth:`open` the swarm, one :meth:`session`, :meth:`close`. A
    benchmark opens the swarm once and runs a session per planner on it: every session after
    the first reconfigures the workers under a fresh run id, which resets them (no loaded
    layers, no queued jobs or transfers, a fresh clock; frames of an earlier session are
    dropped as stale), so no session inherits another's state. The swarm's own run id
    (``swarm_run``: the coordinator's liveliness token and every seal) stays for its lifetime;
    the first session runs under it.
    """

    def __init__(self, conf: LaunchConfig, hooks: Hooks | None = None) -> None:
        self.conf = conf
        self.s = conf.scenario
        self.hooks = hooks or Hooks()
        self.hello: dict[int, dict] = {}
        self.stats: dict[int, dict] = {}
        self.lost: set[int] = set()
        self.stopping = False
        self.swarm = None
        self.hosts = None  # the run's hosts (splitinfer.runtime.hosts), open while the swarm is
        self._hosts_stack = None
        self._hosts_report: dict = {}
        self.startups = 0  # times workers were started and configured from scratch
        self.processes = 0  # worker processes this coordinator started at start-up
        self.startup_s: float | None = None
        self._used = False  # the workers have served a session since they were configured
        self.records = SessionRecords(self.hooks)
        self.assets = NetAssets(conf.images_dir)
        self.running = False  # past start-up: a hello now is a (re)join
        self.faults = FaultPlan(conf.faults)
        self.slot_starts: list[float] = []
        self._init_failures()
        self.dilation = 1.0  # set by _check_backend / the start-up probe (--time-dilation auto)
        self.dilation_why = ""
        self.pongs: list[tuple[int, int, float]] = []
        self.configured: dict[int, dict] = {}
        self.slot_ready: dict[int, dict] = {}
        self.ready_stage: dict[int, tuple[float, int]] = {}

    @property
    def profile(self):
        return self.assets.profile

    @property
    def images(self):
        return self.assets.images

    def _new_session(self) -> None:
        self.records.renew()
        self.configured: dict[int, dict] = {}
        self.slot_ready: dict[int, dict] = {}
        self.ready_stage: dict[int, tuple[float, int]] = {}  # virtual clock: request -> (ready_t, uav)

    # --- the swarm -----------------------------------------------------------------------------

    def open(self) -> "Coordinator":
        """Start (or wait for) the workers and configure them: the one start-up of a swarm."""
        import contextlib

        from splitinfer.runtime.hosts import open_hosts
        from splitinfer.runtime.swarm import Swarm

        s, conf = self.s, self.conf
        t0 = time.monotonic()
        self._check_backend()
        self.kinds = s.device_kinds()
        weights_msg(s)  # a missing weights file fails before anything starts
        check_before_start(s, conf.images_dir)  # so do a net that cannot fit and missing images
        conf.hosts.check(s.clock)
        if conf.hosts.radio == "tc" and conf.backend == "native":
            raise UserError("--radio tc is an emulated radio: it does not go with --backend native")
        if conf.hosts.hosts != "local" and (conf.external or conf.listen):
            raise UserError("--hosts netns starts its own workers on its own links: drop --external and --listen")
        key = conf.secret if conf.secret is not None else resolve_secret(None, generate=not conf.external)
        self._hosts_stack = contextlib.ExitStack()
        try:
            self.hosts = hosts = self._hosts_stack.enter_context(open_hosts(conf.hosts, s.uavs))
            self.listen = conf.listen or hosts.hub_listen()
            hub = _local_endpoint(self.listen)
            self.swarm = Swarm(conf.swarm, self.listen, s.uavs, key, self.records.swarm_run, conf.lease_s,
                               hosts.shared_memory,
                               start_method=None if conf.external else conf.start_method).open()
            self.pump = EventPump(self.swarm, self.faults)
            self.pump.connect(self._handle, self._exited, self._recover_pending)
        except BaseException:
            self.close()
            raise
        held_back = self.faults.held_back()
        self.lost |= held_back  # they join mid-run (--fault join:UAV@S)

        def spawn(uav: int) -> None:
            self.swarm.spawn(uav, self._device_arg(self.kinds[uav]), hub, hosts.worker_args(uav),
                             prefix=hosts.prefix(uav))
            self.hooks.worker(uav, "starting", self.kinds[uav].name)

        self._spawn = spawn
        try:
            if not conf.external:
                self._start_workers(hub, held_back)
            # while the workers start (the fork server imports torch): the net, its costs and the images
            self.hooks.phase("preparing the net and images")
            self._prepare_net()
            self.hooks.phase(f"waiting for {s.uavs} UAV workers on {self.listen}"
                             + (" (start them with splitinfer worker)" if conf.external else ""))
            self._wait_hellos(t0 + conf.join_timeout_s)
            self._configure(time.monotonic() + 60.0)
        except BaseException:
            self.close()
            raise
        self.startups += 1
        self._used = False
        self.startup_s = time.monotonic() - t0
        return self

    def _start_workers(self, hub: str, held_back: set[int]) -> None:
        """Every UAV in a worker process, grouped by ``plan_groups``; a UAV a fault kills, freezes
        or starts late gets a process of its own, so its fault hits it alone."""
        from devices.grouping import plan_groups

        alone = {f.uav for f in self.conf.faults}
        start = [u for u in range(self.s.uavs) if u not in held_back]
        groups = [[u] for u in start if u in alone]
        groups += plan_groups([u for u in start if u not in alone], self.conf.uavs_per_process)
        hosts = self.hosts
        self.swarm.start_groups([[(u, self._device_arg(self.kinds[u])) for u in g] for g in groups], hub,
                                {u: hosts.worker_args(u) for u in start}, {u: hosts.prefix(u) for u in start})
        self.processes = len(self.swarm.procs)
        for members in groups:
            for u in members:
                self.hooks.worker(u, "starting", f"{self.kinds[u].name}, process {self.swarm.group_of[u] + 1} of "
                                                 f"{self.processes} ({self.conf.start_method})")

    def _prepare_net(self) -> None:
        self.assets.prepare(self.s)
        self.swarm.reserve(self.assets.profile.input_bytes)  # the captured images go out of its shared-memory pool

    def close(self) -> None:
        """Stop every worker (collecting their counters), close the session, remove the run's
        hosts; idempotent."""
        try:
            if self.swarm is not None:
                try:
                    if not self.stopping:
                        self.hooks.phase("stopping workers")
                        self._stop_workers()
                finally:
                    self._rejected = self._rejections()
                    self.swarm.close()
                    self.swarm = None
        finally:
            stack, self._hosts_stack = self._hosts_stack, None
            if stack is not None:
                try:
                    if self.hosts is not None:
                        self._hosts_report = self.hosts.report()  # the links' counters, before they go
                finally:
                    self.hosts = None
                    stack.close()

    def worker_facts(self) -> dict:
        return {str(u): {k: h.get(k) for k in ("device", "pid", "host", "memory_bytes")}
                for u, h in sorted(self.hello.items())}

    # --- sessions ------------------------------------------------------------------------------

    def session(self, planner, workload, issue: str = "at_offset", scenario: Scenario | None = None) -> RunResult:
        """Run ``workload``'s slots with ``planner`` on the open swarm; workers reset first.

        ``issue``: ``"at_offset"`` (each request at its arrival offset) or ``"on_completion"``
        (one at a time: the next when the previous has ended). ``scenario`` may change anything
        but the roster (UAV count and device kinds), e.g. the slots and requests of a sweep.
        """
        self._begin_session(planner, workload, issue, scenario)
        t0 = time.monotonic()
        self._run_slots()
        return self._run_result(planner.name, time.monotonic() - t0, time.monotonic() - t0, {})

    def online_session(self, planner, workload, arrivals, per_slot: float) -> RunResult:
        """Like :meth:`session`, but requests come from ``arrivals`` as they are issued (e.g. by
        LoadGen): positions per slot from a forecast of ``per_slot`` requests, each request placed
        when it arrives (:mod:`splitinfer.runtime.online`). ``workload`` gives the hot and start cells."""
        if self.s.clock == "virtual":
            raise UserError("online requests arrive on the wall clock: they cannot run on the virtual clock")
        self._begin_session(planner, workload, "at_offset", None)
        t0 = time.monotonic()
        self._run_online(arrivals, per_slot)
        return self._run_result(planner.name, time.monotonic() - t0, time.monotonic() - t0, {})

    def _begin_session(self, planner, workload, issue: str, scenario: Scenario | None) -> None:
        """Workers reset (unless fresh from start-up), the session's planner and workload set."""
        if self.swarm is None:
            raise RuntimeError("session() needs an open swarm")
        if scenario is not None:
            if scenario.uavs != self.s.uavs or [k.name for k in scenario.device_kinds()] != [k.name for k in self.kinds]:
                raise UserError("a session cannot change the swarm's UAVs or their device kinds")
            self.s = scenario
        if self._used or self.assets.stale(self.s):
            self._new_session()
            if self.assets.stale(self.s):
                self._prepare_net()
            self.hooks.phase("resetting the workers")
            self._configure(time.monotonic() + 60.0)
        self._used = True
        self.running = True
        self.planner, self.workload, self.issue = planner, workload, issue
        self.hooks.phase(f"running {self.s.slots} slots with {planner.name}")

    def _run_result(self, planner_name: str, run_s: float, wall_s: float, worker_stats: dict) -> RunResult:
        s = self.s
        self.hooks.phase("checking decisions against the unsplit model")
        records = self.records.finish(s, self.images.images)
        clock_label = self.figures_label()
        summary = summarize(records, clock_label, worker_stats, wall_s, self.startup_s or 0.0, self.dilation)
        summary["backend"] = self.conf.backend
        summary["memory"] = self.records.memory()
        summary["dilation_why"] = self.dilation_why
        summary["run_s"] = run_s
        summary["processes"] = self.processes
        summary["images"] = self.images.source
        summary["planner"] = planner_name
        summary["rejected"] = self._rejections() if self.swarm is not None else self._rejected
        summary["faults"] = self.faults.summary()
        summary["recovery"] = dict(self.recovery)
        summary["slot_starts_s"] = self.slot_starts  # seconds after the first slot began
        summary["hosts"] = self.hosts.report() if self.hosts is not None else self._hosts_report
        config = {"scenario": s.to_json(), "planner": planner_name, "run_id": self.records.run_id,
                  "images": self.images.source, "hub": self.listen, "external_workers": self.conf.external,
                  "hosts": self.conf.hosts.to_json(),
                  "start_method": None if self.conf.external else self.conf.start_method,
                  "processes": self.processes, "hot_cells": list(self.workload.hot_cells), "clock": s.clock,
                  "figures": clock_label, "backend": self.conf.backend, "dilation": self.dilation,
                  "workers": self.worker_facts()}
        return RunResult(config, records, summary, self.records.slots(), self.records.ready())

    # --- a launch ------------------------------------------------------------------------------

    def run(self) -> RunResult:
        """One launch: the swarm, one session of the scenario's workload with ``conf.planner``."""
        from planner.planners.registry import make_planner
        from splitinfer.core.workload import make_workload

        conf = self.conf
        t0 = time.monotonic()
        # an unknown planner, or a policy that does not fit, fails before anything starts
        planner = make_planner(conf.planner, self.s, **({"policy": conf.policy} if conf.policy else {}))
        self.open()
        try:
            self.hooks.phase(f"swarm ready in {self.startup_s:.1f} s; running {self.s.slots} slots")
            self._used = True
            self.planner, self.workload, self.issue = planner, make_workload(self.s, len(self.images)), "at_offset"
            run_start = time.monotonic()
            self.running = True
            self.faults.begin(self._spawn, self.swarm.pid, lambda u: u not in self.lost)
            try:
                self._run_slots()
            finally:
                self.faults.stop()
            run_s = time.monotonic() - run_start
        finally:
            self.close()
        result = self._run_result(conf.planner, run_s, 0.0, self.stats)
        result.summary["wall_s"] = time.monotonic() - t0
        return result


    # --- backend and clock ---------------------------------------------------------------------

    def _check_backend(self) -> None:
        conf, s = self.conf, self.s
        if conf.backend not in ("emulated", "native"):
            raise UserError(f"--backend must be emulated or native, got {conf.backend!r}")
        f = conf.time_dilation
        if f != "auto" and not (isinstance(f, (int, float)) and 1 <= f < 1e6):
            raise UserError(f"--time-dilation must be auto or a factor >= 1, got {f!r}")
        if conf.backend == "native" and s.clock == "virtual":
            raise UserError("--backend native runs on the wall clock; it cannot use the virtual clock")
        if s.clock == "virtual" or conf.backend == "native" or f == "auto":
            self.dilation = 1.0  # auto: chosen once the slots are planned and the workers measured
        else:
            self.dilation = float(f)
            self.dilation_why = f"time dilation F = {self.dilation:g} (asked for)"

    def _device_arg(self, kind) -> str:
        """A spawned worker's ``--device``: a built-in kind's name, or a file holding the kind."""
        from splitinfer.core.config import DEVICE_KINDS
        from splitinfer.core.config.kinds import kind_table

        if kind.name in DEVICE_KINDS:
            return kind.name
        return str(self.swarm.private_file(f"{kind.name}.toml", kind_table(kind)))

    def worker_clock(self) -> str:
        return "native" if self.conf.backend == "native" else self.s.clock

    def figures_label(self) -> str:
        if self.s.clock == "virtual":
            return "modeled"
        if self.conf.backend == "native":
            return "native"
        return "measured" if self.dilation == 1.0 else f"measured at {self.dilation:g}x dilation"


def _local_endpoint(listen: str) -> str:
    """Where workers on this host connect for a hub listening on ``listen``."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def run_launch(conf: LaunchConfig, hooks: Hooks | None = None) -> RunResult:
    return Coordinator(conf, hooks).run()
