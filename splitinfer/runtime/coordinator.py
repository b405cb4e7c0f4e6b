"""The coordinator: starts (or waits for) the UAV workers, runs the time slots, measures.

Per slot t the planner plans positions and routes, the cost model predicts every request, the
workers enter the slot and each request is injected by sending the capturing UAV its image; the
slot ends when every request has completed or failed (bounded). Under the virtual clock the
requests carry modeled times and the swarm's stages are released in order of readiness. Every
accepted request ends as a :class:`~splitinfer.runtime.records.RequestRecord`, completed or
failed with a reason.

:class:`Coordinator` owns the life cycle (:meth:`~Coordinator.open`, :meth:`~Coordinator.session`,
:meth:`~Coordinator.online_session`, :meth:`~Coordinator.close`, :meth:`~Coordinator.run`): the
swarm and its hosts, the start-up (its time, how often, how many worker processes
:mod:`~splitinfer.runtime.starter` started), the scenario of the session, and the
:class:`RunResult` it reads back from the parts. The work is the parts'
(:mod:`~splitinfer.runtime.parts` says who calls whom): the session's records
(:mod:`~splitinfer.runtime.session`), the prepared net (:mod:`~splitinfer.runtime.assets`),
the time dilation (:mod:`~splitinfer.runtime.dilation`), membership and rejoins
(:mod:`~splitinfer.runtime.membership`), the handshake (:mod:`~splitinfer.runtime.handshake`),
the slot loops (:mod:`~splitinfer.runtime.slots`, :mod:`~splitinfer.runtime.online`), entering
a slot (:mod:`~splitinfer.runtime.entry`), the injectors (:mod:`~splitinfer.runtime.injectors`),
recovery from losses (:mod:`~splitinfer.runtime.recovery`) and the message table
(:mod:`~splitinfer.runtime.handlers`), all over one event pump (:mod:`~splitinfer.runtime.pump`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError
from splitinfer.core.secret import resolve as resolve_secret
from splitinfer.runtime.assets import NetAssets, weights_msg
from splitinfer.runtime.dilation import TimeDilation
from splitinfer.runtime.faults import FaultPlan
from splitinfer.runtime.hooks import Hooks
from splitinfer.runtime.hosts import HostsConfig
from splitinfer.runtime.parts import Parts, build_parts
from splitinfer.runtime.prechecks import check_before_start, check_hosts
from splitinfer.runtime.records import RequestRecord, summarize
from splitinfer.runtime.session import SessionRecords
from splitinfer.runtime.starter import WorkerStarter, local_endpoint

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
    router: bool = False  # this coordinator is the swarm's Zenoh router: a star, workers connect to it alone
    hub: str | None = None  # the endpoint of a Zenoh router run elsewhere (splitinfer hub): a star through it
    tls: bool = False  # mutual TLS on every link, certificates from a CA made from the secret, access control

    @property
    def zenoh_mode(self) -> str:
        """The coordinator's Zenoh session: ``peer`` (a mesh), ``router`` or ``client`` (a star)."""
        return "client" if self.hub else "router" if self.router else "peer"


@dataclass
class RunResult:
    config: dict
    records: list[RequestRecord]
    summary: dict
    slots: list = field(default_factory=list)  # (SwarmState, SlotPlan) per slot, as planned
    slot_ready: list = field(default_factory=list)  # per slot: each UAV's held and freshly loaded layers

    def to_json(self) -> dict:
        return {"config": self.config, "requests": [r.to_json() for r in self.records], "summary": self.summary}


class Coordinator:
    """A swarm's life cycle and the result of each session on it.

    A launch is :meth:`run`: :meth:`open` the swarm, one :meth:`session`, :meth:`close`. A
    benchmark opens the swarm once and runs a session per planner on it: every session after
    the first reconfigures the workers under a fresh run id, which resets them (no loaded
    layers, no queued jobs or transfers, a fresh clock; frames of an earlier session are
    dropped as stale), so no session inherits another's state. The swarm's own run id (its
    liveliness token and every seal) stays for its lifetime; the first session runs under it.
    """

    def __init__(self, conf: LaunchConfig, hooks: Hooks | None = None) -> None:
        self.conf = conf
        self.s = conf.scenario
        self.hooks = hooks or Hooks()
        self.records = SessionRecords(self.hooks)
        self.assets = NetAssets(conf.images_dir)
        self.time_dilation = TimeDilation(conf, self.hooks)
        self.faults = FaultPlan(conf.faults)
        self.swarm = None
        self.hosts = None  # the run's hosts (splitinfer.runtime.hosts), open while the swarm is
        self.parts: Parts | None = None  # built once the swarm is open
        self.kinds: list = []  # per UAV, its device kind (set at start-up)
        self.listen: str | None = None  # the hub's endpoint
        self._starter: WorkerStarter | None = None  # starts this coordinator's workers
        self._hosts_stack = None
        self._hosts_report: dict = {}
        self._rejected: dict = {}
        self.startups = 0  # times workers were started and configured from scratch
        self.processes = 0  # worker processes this coordinator started at start-up
        self.startup_s: float | None = None
        self._used = False  # the workers have served a session since they were configured
        self.slot_starts: list[float] = []  # seconds after the first slot began (or the faults' clock)

    @property
    def images(self):
        return self.assets.images

    @property
    def dilation(self) -> float:
        return self.time_dilation.factor

    @property
    def dilation_why(self) -> str:
        return self.time_dilation.why

    def figures_label(self) -> str:
        return self.time_dilation.figures_label(self.s.clock)

    def use_dilation(self, f: float | str) -> None:
        """The dilation of the sessions from now on, ``"auto"`` or a factor (a benchmark compares
        them on one swarm); the next session's reset gives the workers its clock."""
        self.conf.time_dilation = f
        self.time_dilation.reset(self.s.clock)

    def worker_facts(self) -> dict:
        return self.parts.membership.facts() if self.parts is not None else {}

    # --- the swarm -----------------------------------------------------------------------------

    def open(self) -> "Coordinator":
        """Start (or wait for) the workers and configure them: the one start-up of a swarm."""
        import contextlib

        from splitinfer.runtime.hosts import open_hosts
        from splitinfer.runtime.swarm import Swarm

        s, conf = self.s, self.conf
        t0 = time.monotonic()
        self.time_dilation.check(s.clock)
        self.kinds = s.device_kinds()
        weights_msg(s)  # a missing weights file fails before anything starts
        check_before_start(s, conf.images_dir)  # so do a net that cannot fit and missing images
        check_hosts(conf)
        key = conf.secret if conf.secret is not None else resolve_secret(None, generate=not conf.external)
        self._hosts_stack = contextlib.ExitStack()
        try:
            star = conf.zenoh_mode != "peer"
            self.hosts = hosts = self._hosts_stack.enter_context(open_hosts(conf.hosts, s.uavs, star))
            self.listen = conf.hub or conf.listen or hosts.hub_listen()
            if conf.tls:
                from devices.zconf import tls_endpoint

                self.listen = tls_endpoint(self.listen)
            self.swarm = Swarm(conf.swarm, self.listen, s.uavs, key, self.records.swarm_run, conf.lease_s,
                               hosts.shared_memory, start_method=None if conf.external else conf.start_method,
                               mode=conf.zenoh_mode, tls=conf.tls).open()
            self.parts = build_parts(conf, self.swarm, hosts, self.faults, self.records, self.assets,
                                     self.time_dilation, self.hooks, self.kinds)
            self._starter = WorkerStarter(self.swarm, hosts, self.kinds, local_endpoint(self.listen), self.hooks)
        except BaseException:
            self.close()
            raise
        held_back = self.faults.held_back()
        self.parts.membership.hold_back(held_back)  # they join mid-run (--fault join:UAV@S)
        try:
            if not conf.external:  # a UAV a fault hits gets a process of its own
                self.processes = self._starter.start([u for u in range(s.uavs) if u not in held_back],
                                                     {f.uav for f in conf.faults}, conf.uavs_per_process,
                                                     conf.start_method)
            # while the workers start (the fork server imports torch): the net, its costs and the images
            self.hooks.phase("preparing the net and images")
            self._prepare_net()
            self.hooks.phase(f"waiting for {s.uavs} UAV workers on {self.listen}"
                             + (" (start them with splitinfer worker)" if conf.external else ""))
            self.parts.membership.wait_hellos(t0 + conf.join_timeout_s, conf.join_timeout_s)
            self._configure(time.monotonic() + 60.0)
        except BaseException:
            self.close()
            raise
        self.startups += 1
        self._used = False
        self.startup_s = time.monotonic() - t0
        return self

    def _prepare_net(self) -> None:
        self.assets.prepare(self.s)
        self.swarm.reserve(self.assets.profile.input_bytes)  # the captured images go out of its shared-memory pool

    def _configure(self, deadline: float) -> None:
        membership = self.parts.membership
        self.parts.handshake.configure(membership.alive(), membership.roster(), deadline)

    def close(self) -> None:
        """Stop every worker (collecting their counters), close the session, remove the run's
        hosts; idempotent."""
        try:
            if self.swarm is not None:
                membership = self.parts.membership
                try:
                    if not membership.stopping:
                        self.hooks.phase("stopping workers")
                        membership.stop_workers(self.records.run_id)
                finally:
                    self._rejected = membership.rejections()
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

    # --- sessions ------------------------------------------------------------------------------

    def session(self, planner, workload, issue: str = "at_offset", scenario: Scenario | None = None) -> RunResult:
        """Run ``workload``'s slots with ``planner`` on the open swarm; workers reset first.

        ``issue``: ``"at_offset"`` (each request at its arrival offset) or ``"on_completion"``
        (one at a time: the next when the previous has ended). ``scenario`` may change anything
        but the roster (UAV count and device kinds), e.g. the slots and requests of a sweep.
        """
        self._begin_session(planner, scenario)
        t0 = time.monotonic()
        self.slot_starts = self.parts.slots.run(self.s, planner, workload, issue, since=self.faults.t0)
        return self._run_result(planner, workload, time.monotonic() - t0, time.monotonic() - t0, {})

    def online_session(self, planner, workload, arrivals, per_slot: float) -> RunResult:
        """Like :meth:`session`, but requests come from ``arrivals`` as they are issued (e.g. by
        LoadGen): positions per slot from a forecast of ``per_slot`` requests, each request placed
        when it arrives (:mod:`splitinfer.runtime.online`). ``workload`` gives the hot and start cells."""
        if self.s.clock == "virtual":
            raise UserError("online requests arrive on the wall clock: they cannot run on the virtual clock")
        self._begin_session(planner, None)
        t0 = time.monotonic()
        self.slot_starts = self.parts.online.run(self.s, planner, workload, arrivals, per_slot)
        return self._run_result(planner, workload, time.monotonic() - t0, time.monotonic() - t0, {})

    def _begin_session(self, planner, scenario: Scenario | None) -> None:
        """Workers reset (unless fresh from start-up), the session's scenario set."""
        if self.swarm is None:
            raise RuntimeError("session() needs an open swarm")
        parts = self.parts
        if scenario is not None:
            if scenario.uavs != self.s.uavs or [k.name for k in scenario.device_kinds()] != [k.name for k in self.kinds]:
                raise UserError("a session cannot change the swarm's UAVs or their device kinds")
            self.s = scenario
            parts.handshake.use(scenario)
        if self._used or self.assets.stale(self.s):
            self.records.renew()  # a fresh run id: the workers reset when configured under it
            parts.handshake.reset()
            parts.entry.reset()
            parts.virtual.reset()
            if self.assets.stale(self.s):
                self._prepare_net()
            self.hooks.phase("resetting the workers")
            self._configure(time.monotonic() + 60.0)
        self._used = True
        parts.membership.serve()
        self.hooks.phase(f"running {self.s.slots} slots with {planner.name}")

    def _run_result(self, planner, workload, run_s: float, wall_s: float, worker_stats: dict,
                    planner_name: str | None = None) -> RunResult:
        from planner.policy.files import served_history

        s, conf, parts = self.s, self.conf, self.parts
        planner_name = planner_name or planner.name
        policy = served_history(planner)  # a learned planner's file and what trained it; None for others
        self.hooks.phase("checking decisions against the unsplit model")
        records = self.records.finish(s, self.images.images)
        clock_label = self.figures_label()
        summary = summarize(records, clock_label, worker_stats, wall_s, self.startup_s or 0.0, self.dilation)
        summary["backend"] = conf.backend
        summary["memory"] = self.records.memory()
        summary["plans_refused"] = self.records.refused()
        summary["dilation_why"] = self.dilation_why
        summary["run_s"] = run_s
        summary["processes"] = self.processes
        summary["images"] = self.images.source
        summary["planner"] = planner_name
        summary["policy"] = policy
        summary["rejected"] = parts.membership.rejections() if self.swarm is not None else self._rejected
        summary["faults"] = self.faults.summary()
        summary["recovery"] = parts.recovery.counters()
        summary["slot_starts_s"] = self.slot_starts  # seconds after the first slot began
        summary["hosts"] = self.hosts.report() if self.hosts is not None else self._hosts_report
        config = {"scenario": s.to_json(), "planner": planner_name, "policy": policy, "run_id": self.records.run_id,
                  "images": self.images.source, "hub": self.listen, "external_workers": conf.external,
                  "hosts": conf.hosts.to_json(), "start_method": None if conf.external else conf.start_method,
                  "processes": self.processes, "hot_cells": list(workload.hot_cells), "clock": s.clock,
                  "figures": clock_label, "backend": conf.backend, "dilation": self.dilation,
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
        membership = self.parts.membership
        try:
            self.hooks.phase(f"swarm ready in {self.startup_s:.1f} s; running {self.s.slots} slots")
            self._used = True
            workload = make_workload(self.s, len(self.images))
            run_start = time.monotonic()
            membership.serve()
            self.faults.begin(self._starter.spawn, self.swarm.pid, lambda u: not membership.is_lost(u))
            try:
                self.slot_starts = self.parts.slots.run(self.s, planner, workload, since=self.faults.t0)
            finally:
                self.faults.stop()
            run_s = time.monotonic() - run_start
        finally:
            self.close()
        result = self._run_result(planner, workload, run_s, 0.0, membership.stats(), conf.planner)
        result.summary["wall_s"] = time.monotonic() - t0
        return result


def run_launch(conf: LaunchConfig, hooks: Hooks | None = None) -> RunResult:
    return Coordinator(conf, hooks).run()
