"""Exhaustive placement for instances small enough to list: the queued optimum at fixed positions."""
from __future__ import annotations

import itertools

from splitinfer.core.plan import SwarmState

from planner.solvers.scoring import QueuedScorer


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
