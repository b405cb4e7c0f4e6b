"""The queued objective every search optimises: a slot's total FIFO-queued latency at fixed positions.

:class:`QueuedScorer` scores routes with :func:`splitinfer.core.latency.simulate`, the cost model
the runtime's predictions use; one call of :meth:`QueuedScorer.total` is one *evaluated move*,
the unit of every search budget (:mod:`planner.solvers.budgets`).
"""
from __future__ import annotations

from typing import Mapping

from splitinfer.core.caps import within_cap
from splitinfer.core.latency import Timed, simulate
from splitinfer.core.plan import SwarmState, compute_use, in_fifo_order, memory_use, rate_fn


class QueuedScorer:
    """Total FIFO-queued latency of routes at fixed positions (rates computed once)."""

    def __init__(self, state: SwarmState, positions: Mapping[int, int]) -> None:
        self.state = state
        self.rates = rate_fn(state, positions)
        self.e = state.mults_per_s()
        self.reqs = in_fifo_order(state.requests)
        self.mem = {u.uav_id: u.kind.memory_bytes for u in state.uavs}
        self.cap = {u: state.compute_cap(u) for u in state.uav_ids}

    def total(self, routes: Mapping[int, tuple[int, ...]]) -> float:
        timed = [Timed(r.request_id, r.source, r.offset_s, tuple(routes[r.request_id])) for r in self.reqs]
        finish = simulate(self.state.profile, timed, self.e, self.rates)
        return sum(finish[t.request_id] - t.arrival_s for t in timed)

    def feasible(self, routes: Mapping[int, tuple[int, ...]]) -> bool:
        mem = memory_use(self.state, routes)
        cpu = compute_use(self.state, routes)
        return all(mem[u] <= self.mem[u] and within_cap(cpu[u], self.cap[u]) for u in self.state.uav_ids)
