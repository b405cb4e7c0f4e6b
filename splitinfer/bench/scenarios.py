"""LoadGen's scenarios as seeded request schedules, generated apart from the system under test.

Every planner of a bench run is given the same :class:`Schedule`: the same hot cells, start
cells, and requests (source UAV, slot, offset into the slot, image). Only the seed and the
scenario decide it, never the planner or the runtime.

- ``single-stream`` (LoadGen's SingleStream): one request at a time. The next request is issued
  when the previous one has been decided (``issue="on_completion"``), so nothing queues; the
  latency to compare with is the cost model's isolated latency. Requests are spread evenly over
  the slots, sources drawn uniformly.
- ``server`` (LoadGen's Server): Poisson arrivals at ``rate`` requests per second for the whole
  swarm (exponential gaps), issued at their arrival times whatever the swarm is doing. A rate is
  *sustained* when every request completes and the measured p99 stays within the latency bound.
- ``offline`` (LoadGen's Offline): every request of a slot issued at the slot's start; the
  figure of merit is throughput (requests per second of slot makespan).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError
from splitinfer.core.plan import Request
from splitinfer.bench import SCENARIOS
from splitinfer.core.workload import Workload, make_workload


@dataclass(frozen=True)
class Schedule:
    """A seeded workload plus how its requests are issued."""

    scenario: str  # one of SCENARIOS
    workload: Workload
    issue: str  # "at_offset" (issued at slot start + offset) or "on_completion" (one at a time)
    rate: float | None = None  # server: requests per second for the whole swarm

    @property
    def requests(self) -> tuple[Request, ...]:
        return self.workload.requests

    def describe(self) -> str:
        n = len(self.requests)
        if self.scenario == "server":
            return f"server: Poisson arrivals at {self.rate:g} requests/s ({n} requests)"
        if self.scenario == "offline":
            return f"offline: every slot's requests issued at its start ({n} requests)"
        return f"single-stream: one request at a time ({n} requests)"


def make_schedule(s: Scenario, scenario: str, n_images: int, rate: float | None = None) -> Schedule:
    """The schedule of ``scenario`` for ``s`` (its seed, slots, slot length, request count)."""
    if scenario not in SCENARIOS:
        raise UserError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    base = make_workload(s, n_images)  # hot cells and start cells, from the seed alone
    rng = np.random.default_rng([s.seed, SCENARIOS.index(scenario), 11])
    n_images = max(n_images, 1)
    if scenario == "server":
        if rate is None or not (rate > 0 and np.isfinite(rate)):
            raise UserError("--loadgen-scenario server needs --rate R (requests per second, > 0)")
        horizon = s.slots * s.slot_s
        if rate * horizon > 1e6:
            raise UserError(f"--rate {rate:g} over {horizon:g} s is over a million requests")
        times, t = [], 0.0
        while True:
            t += float(rng.exponential(1.0 / rate))
            if t >= horizon:
                break
            times.append(t)
        reqs = [_request(k, s, rng, n_images, min(int(t // s.slot_s), s.slots - 1), t) for k, t in enumerate(times)]
        return Schedule(scenario, Workload(base.hot_cells, base.start_cells, tuple(reqs)), "at_offset", rate)
    if rate is not None:
        raise UserError(f"--rate is for --loadgen-scenario server, not {scenario}")
    reqs = []
    per_slot = _spread(s.requests, s.slots)
    k = 0
    for slot, n in enumerate(per_slot):
        for i in range(n):
            offset = 0.0 if scenario == "offline" else i * s.slot_s / max(n, 1)
            reqs.append(_request(k, s, rng, n_images, slot, slot * s.slot_s + offset))
            k += 1
    issue = "on_completion" if scenario == "single-stream" else "at_offset"
    return Schedule(scenario, Workload(base.hot_cells, base.start_cells, tuple(reqs)), issue)


def _spread(n: int, slots: int) -> list[int]:
    """``n`` requests over ``slots`` slots as evenly as possible (earlier slots take the rest)."""
    return [n // slots + (1 if k < n % slots else 0) for k in range(slots)]


def _request(rid: int, s: Scenario, rng, n_images: int, slot: int, t: float) -> Request:
    return Request(rid, int(rng.integers(0, s.uavs)), slot, float(t - slot * s.slot_s), int(rng.integers(0, n_images)))
