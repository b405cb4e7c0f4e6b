"""Placement at given positions, the best of two searches: the flow MILP (:mod:`planner.solvers.milp`,
HiGHS, warm-started by the greedy routes) solves the paper's *isolated* objective, then the
queue-aware local search (:mod:`planner.solvers.local_search`) polishes the MILP's and greedy's
plans on the *queued* objective the runtime shows. Every budget is a count (MILP nodes,
evaluated moves), so a seeded run gives the same plan on any machine.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Mapping

from splitinfer.core.plan import SwarmState

from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES
from planner.solvers.list_scheduling import greedy_routes
from planner.solvers.local_search import improve
from planner.solvers.milp import ExactResult, solve_placement
from planner.solvers.scoring import QueuedScorer


@dataclass
class Placement:
    routes: dict[int, tuple[int, ...]]
    total: float  # queued total of ``routes``
    feasible: bool
    milp: ExactResult
    search_s: float = 0.0  # time the local search took (reported, never a budget)


def place_at(state: SwarmState, positions: Mapping[int, int], search_moves: int = SEARCH_MOVES,
             node_limit: int = MILP_NODES, time_limit_s: float = 60.0) -> Placement:
    """MILP placement (isolated objective) and greedy's, each searched on the queued objective; the better."""
    scorer = QueuedScorer(state, positions)
    warm = greedy_routes(state, positions)
    milp = solve_placement(state, positions, time_limit_s=time_limit_s, node_limit=node_limit,
                           warm=warm if scorer.feasible(warm) else None)
    cand = []
    t0 = time.perf_counter()
    for routes in (r for r in (milp.routes, warm) if r is not None):
        routes, total = improve(scorer, routes, moves=search_moves) if search_moves else (routes, scorer.total(routes))
        cand.append((not scorer.feasible(routes), total, routes))
    infeasible, total, routes = min(cand, key=lambda t: t[:2])
    return Placement(routes, total, not infeasible, milp, time.perf_counter() - t0)
