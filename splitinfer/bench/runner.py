"""Planners head to head on one swarm: validate everything, start the swarm once, run one
session per planner and repeat on it (workers reset between sessions), and collect the sessions.

Repeats interleave the planners (repeat 1: every planner, then repeat 2: every planner, ...),
so a drift in the host's load spreads over all of them instead of landing on one.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError
from splitinfer.runtime.hosts import HostsConfig

from splitinfer.bench.metrics import Session
from splitinfer.bench.scenarios import Schedule, make_schedule

#: the head-to-head's planners when none are named; the reference joins where affordable
DEFAULT_PLANNERS = ("ppo", "ppo-raw", "imitation", "greedy", "random", "static")
#: the reference planner (proven optimal where small, else the best plan found with a proven bound)
REFERENCE_NAMES = ("best-known",)
#: the reference is affordable while a slot holds at most this many requests on average
REFERENCE_MAX_PER_SLOT = 12


@dataclass
class BenchConfig:
    """Everything ``splitinfer bench`` runs, parsed once at the edge."""

    scenario: Scenario
    planners: tuple[str, ...]
    schedule: str = "server"  # single-stream | server | offline
    rate: float | None = None  # server: requests per second for the whole swarm
    find_peak: bool = False
    latency_bound_s: float | None = None  # server: p99 bound for "sustained" (default: one slot)
    repeats: int = 1
    policy: str | None = None
    images_dir: str | None = None
    join_timeout_s: float = 180.0
    planner_kwargs: dict = field(default_factory=dict)
    hosts: HostsConfig = field(default_factory=HostsConfig)  # --hosts / --radio / --loss (runtime.hosts)
    loadgen: bool = False  # LoadGen issues the queries; each is placed on arrival (bench.loadgen)
    loadgen_dir: str | None = None  # where each session's LoadGen logs go (set with the run folder)

    def bound_s(self) -> float:
        return self.latency_bound_s if self.latency_bound_s is not None else float(self.scenario.slot_s)


def reference_planner() -> str | None:
    from planner.planners.registry import PLANNERS

    return next((n for n in REFERENCE_NAMES if n in PLANNERS), None)


def default_planners(scenario: Scenario) -> tuple[str, ...]:
    """The default line-up: learned planners only where a policy fits, the reference where affordable."""
    from planner.planners.registry import available

    ok = set(available(scenario))
    names = [n for n in DEFAULT_PLANNERS if n in ok]
    ref = reference_planner()
    if ref and scenario.requests / max(scenario.slots, 1) <= REFERENCE_MAX_PER_SLOT:
        names.append(ref)
    return tuple(names)


def validate_planners(conf: BenchConfig) -> dict:
    """Every planner (and policy) against the scenario, before anything starts; name -> planner."""
    from planner.planners.registry import make_planner, validate

    if not conf.planners:
        raise UserError("--planners names no planner")
    dup = [n for n in conf.planners if conf.planners.count(n) > 1]
    if dup:
        raise UserError(f"planner {dup[0]!r} is named twice")
    validate(conf.planners, conf.scenario, {"ppo": conf.policy})  # names and policies, cheaply
    out = {}
    for name in conf.planners:
        kw = dict(conf.planner_kwargs.get(name, {}))
        if conf.policy and name in ("ppo", "ppo-raw"):
            kw["policy"] = conf.policy
        out[name] = make_planner(name, conf.scenario, **kw)  # raises a one-line error if it cannot serve
    return out


def policy_notes(rows: list[dict]) -> str:
    """A line per learned planner of the table's rows: the policy file its sessions served and what
    trained it (the name alone does not say)."""
    from planner.policy.files import served_line

    return "".join("\n" + served_line(r["planner"], r["policy"]) for r in rows if r.get("policy"))


def schedule_for(conf: BenchConfig, n_images: int, rate: float | None = None) -> Schedule:
    r = rate if rate is not None else conf.rate
    if conf.schedule == "server" and r is None:
        s = conf.scenario
        r = s.requests / (s.slots * s.slot_s)  # the scenario's own mean rate
    return make_schedule(conf.scenario, conf.schedule, n_images, r if conf.schedule == "server" else None)


class SwarmBench:
    """A swarm opened once, serving sessions: ``with SwarmBench(conf, hooks) as b: b.session(...)``."""

    def __init__(self, conf: BenchConfig, hooks=None) -> None:
        from splitinfer.runtime.coordinator import Coordinator, LaunchConfig

        self.conf = conf
        self.hooks = hooks
        self.coordinator = Coordinator(LaunchConfig(conf.scenario, images_dir=conf.images_dir,
                                                    join_timeout_s=conf.join_timeout_s, hosts=conf.hosts), hooks)

    def __enter__(self) -> "SwarmBench":
        self.coordinator.open()
        return self

    def __exit__(self, *exc) -> None:
        self.coordinator.close()

    @property
    def n_images(self) -> int:
        return len(self.coordinator.images)

    @property
    def startups(self) -> int:
        return self.coordinator.startups

    def session(self, name: str, planner, schedule: Schedule, repeat: int = 0, extra_requests: bool = False,
                scenario: Scenario | None = None) -> Session:
        if hasattr(self.hooks, "begin"):
            self.hooks.begin(name, repeat)
        if extra_requests and hasattr(self.hooks, "grow"):
            self.hooks.grow(len(schedule.requests))
        import os

        load0 = os.getloadavg()[0]  # real latencies depend on what else the host runs: say how busy it was
        extra = {}
        if self.conf.loadgen:
            res, extra["loadgen"] = self._loadgen_session(name, planner, schedule, repeat)
        else:
            res = self.coordinator.session(planner, schedule.workload, issue=schedule.issue, scenario=scenario)
        workers = res.config["workers"]
        return Session(name, repeat, res.records, res.slots, res.summary, schedule.issue,
                       {"run_id": res.config["run_id"], "slot_ready": res.slot_ready,
                        "worker_pids": [workers[u]["pid"] for u in sorted(workers, key=int)],
                        "run_s": res.summary["run_s"], "host_load_1min": [load0, os.getloadavg()[0]], **extra})

    def _loadgen_session(self, name: str, planner, schedule: Schedule, repeat: int):
        """One LoadGen test on the swarm: the queries it issues, each placed when it arrives."""
        from pathlib import Path

        from splitinfer.bench.loadgen import LoadGenArrivals, LoadGenPlan

        conf, s = self.conf, self.conf.scenario
        horizon = s.slots * s.slot_s
        rate = schedule.rate if schedule.rate else s.requests / horizon
        per_slot = rate * s.slot_s  # the forecast each slot's positions are planned on
        plan = LoadGenPlan(conf.schedule, s.requests, horizon if conf.schedule == "server" else 0.0, rate,
                           conf.bound_s(), s.seed)
        arrivals = LoadGenArrivals(plan, self.n_images, Path(conf.loadgen_dir or "loadgen") / f"{name}-{repeat}")
        res = self.coordinator.online_session(planner, schedule.workload, arrivals, per_slot)
        return res, arrivals.close()


def run_head_to_head(conf: BenchConfig, hooks=None, on_session=None) -> tuple[list[Session], dict]:
    """Every planner x repeat on one swarm; returns the sessions and facts about the swarm."""
    planners = validate_planners(conf)
    if conf.repeats < 1:
        raise UserError("--repeats must be >= 1")
    sessions: list[Session] = []
    peaks: dict[str, dict] = {}
    with SwarmBench(conf, hooks) as bench:
        schedule = schedule_for(conf, bench.n_images)
        if hasattr(hooks, "total"):
            hooks.total(len(schedule.requests) * len(planners) * conf.repeats)
        for rep in range(conf.repeats):
            for name, planner in planners.items():
                s = bench.session(name, fresh_planner(planner, conf, name), schedule, rep)
                sessions.append(s)
                if on_session:
                    on_session(s)
        if conf.find_peak:
            for name, planner in planners.items():
                peaks[name] = find_peak(bench, conf, name, planner)
        facts = {"startups": bench.startups, "startup_s": bench.coordinator.startup_s,
                 "workers": bench.coordinator.worker_facts(), "schedule": _describe(conf, schedule),
                 "hot_cells": list(schedule.workload.hot_cells), "images": bench.coordinator.images.source}
    if peaks:
        facts["peaks"] = peaks
    return sessions, facts


def _describe(conf: BenchConfig, schedule: Schedule) -> str:
    if not conf.loadgen:
        return schedule.describe()
    from splitinfer.bench.loadgen import LOADGEN_SCENARIOS

    s = conf.scenario
    rate = f" at {schedule.rate:g} requests/s" if conf.schedule == "server" else ""
    return (f"LoadGen {LOADGEN_SCENARIOS[conf.schedule]}{rate} (at least {s.requests} queries), "
            "each placed on arrival")


def fresh_planner(planner, conf: BenchConfig, name: str):
    """A new planner (validated already): seed-driven state from its start in every session."""
    return validate_planners(dataclasses.replace(conf, planners=(name,)))[name]


def find_peak(bench: SwarmBench, conf: BenchConfig, name: str, planner, doublings: int = 5,
              bisections: int = 4) -> dict:
    """The highest server rate this planner sustains: double until it fails, then bisect."""
    from splitinfer.bench.metrics import planner_row

    s = conf.scenario
    bound = conf.bound_s()
    probes = []

    def sustained(rate: float) -> bool:
        sched = schedule_for(dataclasses.replace(conf, schedule="server"), bench.n_images, rate)
        if not sched.requests:
            probes.append({"rate": rate, "requests": 0, "sustained": True, "p99_s": None})
            return True
        sess = bench.session(name, fresh_planner(planner, conf, name), sched, extra_requests=True)
        row = planner_row(name, [sess], s.slot_s, bound)
        probes.append({"rate": rate, "requests": row["requests"], "sustained": row["sustained"],
                       "p99_s": row["measured_p99_s"], "failed": row["failed"], **probe_fidelity(sess)})
        return row["sustained"]

    rate = conf.rate or max(s.requests / (s.slots * s.slot_s), 1e-3)
    lo, hi = 0.0, None
    for _ in range(doublings + 1):
        if sustained(rate):
            lo, rate = rate, rate * 2
        else:
            hi = rate
            break
    if hi is not None:
        for _ in range(bisections):
            mid = (lo + hi) / 2
            if sustained(mid):
                lo = mid
            else:
                hi = mid
    at_peak = next((p for p in reversed(probes) if p["rate"] == lo and p["requests"]), None)
    return {"peak_rate": lo, "first_failing_rate": hi, "latency_bound_s": bound, "probes": probes,
            "capped": hi is None, "at_peak": at_peak}


def probe_fidelity(sess: Session) -> dict:
    """How faithful one probe of the peak search was: measured/predicted per request (median, p95),
    the predicted p99 beside the measured one, the dilation the session ran at, the host lag its
    emulated timeline absorbed (share of the measured time), the coordinator's own stopwatch
    against the prediction, and the hops that ran past their modeled end."""
    from splitinfer.runtime.records import percentile

    sm = sess.summary
    done = [r for r in sess.records if r.status == "completed"]
    hops = [h for r in done for h in r.hops if h.get("late")]
    return {"ratio_median": sm.get("median_ratio"), "ratio_p95": sm.get("ratio_p95"),
            "predicted_p99_s": percentile([sess.predicted(r) for r in done], 99),
            "dilation": sm.get("dilation"), "lag_share": (sm.get("absorbed_lag") or {}).get("share"),
            "e2e_ratio_p50": sm.get("e2e_ratio_p50"),
            "late_jobs": sum(1 for h in hops if h.get("k") == "cpu"),
            "late_transfers": sum(1 for h in hops if h.get("k") == "tx")}
