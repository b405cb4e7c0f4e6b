"""Queue-aware improvement of placements, scored by the runtime's own FIFO latency model.

The MILP in :mod:`planner.exact` is exact for the paper's isolated latency; the runtime's
latency also queues requests that share a UAV's compute or radio (:func:`splitinfer.core.latency.simulate`).
:func:`improve` is a first-improvement local search on that queued objective: move any contiguous
block of a request's layers (one layer, a tail, the whole request) to one UAV, keeping 8a-8b.
:func:`polish` applies it to a finished plan (positions kept) and says what it gained.
:func:`enumerate_routes` is exhaustive for instances small enough to list.

The search's budget is a count of *evaluated moves* (candidates scored on the queued objective),
never seconds, so a seeded plan is the same on any machine and under any load.
:data:`SEARCH_MOVES` is the one budget every planner that searches gets per search.
"""
from __future__ import annotations

import itertools
import time
from typing import Mapping

from splitinfer.core.caps import within_cap
from splitinfer.core.latency import Timed, simulate
from splitinfer.core.plan import SlotPlan, SwarmState, compute_use, in_fifo_order, memory_use, rate_fn

from planner.budgets import SEARCH_MOVES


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


def _moves(routes: dict[int, tuple[int, ...]], ids: list[int], L: int, frozen: Mapping[int, int] | None = None):
    """Move any contiguous block of a request's layers (i..k) to one UAV, longest blocks first;
    the first ``frozen[rid]`` layers of a request stay where they are.

    Blocks include single layers, tails and whole requests. Moving blocks rather than only
    single layers and tails lets the search leave minima where one layer alone cannot move
    without an extra hop (on VGG16 it lowered both ``static``'s and ``ppo``'s latency ~1.5 %).
    """
    for rid, route in routes.items():
        for i in range((frozen or {}).get(rid, 0), L):
            for k in range(L - 1, i - 1, -1):
                for u in ids:
                    if any(v != u for v in route[i:k + 1]):
                        yield rid, route[:i] + (u,) * (k - i + 1) + route[k + 1:]


def improve(scorer: QueuedScorer, routes: Mapping[int, tuple[int, ...]], moves: int = SEARCH_MOVES,
            max_passes: int = 20, frozen: Mapping[int, int] | None = None) -> tuple[dict[int, tuple[int, ...]], float]:
    """First-improvement local search on the queued total, at most ``moves`` evaluated moves.

    ``frozen`` (request id -> layer count): layers already decided that no move may change (the
    imitation expert completing a partly made plan, :mod:`planner.dagger`).

    A move is evaluated when it is scored (moves that would break a cap of a feasible start are
    skipped unscored). Keeps feasibility if it starts feasible. Deterministic: no clock involved.
    """
    best = dict(routes)
    best_total = scorer.total(best)
    keep_feasible = scorer.feasible(best)
    ids = list(scorer.state.uav_ids)
    L = scorer.state.profile.n_layers
    left = moves
    for _ in range(max_passes):
        improved = False
        for rid, route in _moves(best, ids, L, frozen):
            if left <= 0:
                return best, best_total
            cand = {**best, rid: route}
            if keep_feasible and not scorer.feasible(cand):
                continue
            total = scorer.total(cand)
            left -= 1
            if total < best_total - 1e-12:
                best, best_total, improved = cand, total, True
        if not improved:
            break
    return best, best_total


def polish(state: SwarmState, plan: SlotPlan, moves: int = SEARCH_MOVES) -> tuple[SlotPlan, dict]:
    """``plan`` improved by :func:`improve` at its own positions within ``moves`` evaluated moves.

    Never worse on the queued total, and only feasible moves from a feasible plan; a plan that
    already breaks a cap (unmasked policy) is returned unchanged rather than traded for another
    violation. ``info``: ``polish_s`` (time spent) and ``polish_gain`` (share of the total saved).
    """
    if not state.requests or moves <= 0:
        return plan, {"polish_s": 0.0, "polish_gain": 0.0}
    t0 = time.perf_counter()
    scorer = QueuedScorer(state, plan.positions)
    if not scorer.feasible(plan.routes):
        return plan, {"polish_s": time.perf_counter() - t0, "polish_gain": 0.0, "polish_skipped": "infeasible"}
    before = scorer.total(plan.routes)
    routes, after = improve(scorer, plan.routes, moves=moves)
    out = SlotPlan(dict(plan.positions), routes, info=dict(plan.info))
    return out, {"polish_s": time.perf_counter() - t0, "polish_gain": (before - after) / before if before > 0 else 0.0}


def count_routes(state: SwarmState) -> int:
    return len(state.uavs) ** (state.profile.n_layers * len(state.requests))


def enumerate_routes(scorer: QueuedScorer) -> tuple[dict[int, tuple[int, ...]] | None, float]:
    """The feasible placement with the least queued total, by listing all of them."""
    state = scorer.state
    ids = list(state.uav_ids)
    L = state.profile.n_layers
    rids = [r.request_id for r in state.requests]
    best, best_total = None, float("inf")
    single = list(itertools.product(ids, repeat=L))
    for combo in itertools.product(single, repeat=len(rids)):
        routes = dict(zip(rids, combo))
        if not scorer.feasible(routes):
            continue
        total = scorer.total(routes)
        if total < best_total:
            best, best_total = routes, total
    return best, best_total


class Searched:
    """Mixin for a planner's ``+search`` twin: its plan, then :func:`polish` with ``polish_moves``."""

    def __init__(self, scenario, seed=None, polish_moves: int = SEARCH_MOVES, **kwargs) -> None:
        super().__init__(scenario, seed, **kwargs)
        self.polish_moves = polish_moves

    def decide(self, state: SwarmState) -> SlotPlan:
        plan = super().decide(state)
        plan, extra = polish(state, plan, self.polish_moves)
        plan.info.update(extra)
        return plan
