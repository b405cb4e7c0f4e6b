"""``search``: the best plan this machine's searches find (a heuristic, not an optimum).

Formation: a hill climb over legal formations (move one UAV, swap two) from the current and a
compact formation, scored by greedy placement (:func:`climb_formations`); the best two get the
placement step. Placement at given positions (:func:`place_at`): the flow MILP of
:mod:`planner.exact` (HiGHS, warm-started by the greedy routes) solves the paper's *isolated*
objective, then the queue-aware local search (:mod:`planner.search`) polishes the MILP's and
greedy's plans on the *queued* objective the runtime shows. Every budget is a count (formation
rounds, MILP nodes, evaluated moves), so a seeded run gives the same plan on any machine.

Queued latency is what it optimises and no method here proves a queued optimum; ``exact``
(:mod:`planner.exact_planner`) is the reference with a proven bound. ``info``: ``milp_status``
and the MILP's isolated optimum at the chosen formation (``isolated_opt_s``).
This planner was called ``optimal`` until its name was found to promise more than it does.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Mapping

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.base import Planner
from planner.budgets import MILP_NODES, SEARCH_MOVES
from planner.exact import ExactResult, solve_placement
from planner.formation import compact_formation, legal, neighbours
from planner.greedy import greedy_routes
from planner.search import QueuedScorer, improve


def climb_formations(state: SwarmState, rounds: int = 3, keep: int = 2,
                     starts=None) -> list[tuple[float, dict[int, int]]]:
    """The ``keep`` best formations a ``rounds``-round hill climb visits, scored by greedy placement.

    Starts from ``starts`` (default: the current positions and
    :func:`~planner.formation.compact_formation`); each round scores every legal neighbour of the
    best so far. ``(queued total, positions)`` pairs, best first; ``rounds=0`` scores only the starts.
    """
    def score(pos):
        return QueuedScorer(state, pos).total(greedy_routes(state, pos))

    seen: dict[tuple, float] = {}
    best: list[tuple[float, dict[int, int]]] = []
    for pos in starts or (state.positions(), compact_formation(state)):
        key = tuple(sorted(pos.items()))
        if legal(state, pos) and key not in seen:
            seen[key] = score(pos)
            best.append((seen[key], pos))
    best.sort(key=lambda t: t[0])
    for _ in range(rounds):
        cur_total, cur = best[0]
        improved = False
        for cand in neighbours(state, cur):
            key = tuple(sorted(cand.items()))
            if key in seen:
                continue
            seen[key] = score(cand)
            best.append((seen[key], cand))
            improved |= seen[key] < cur_total - 1e-12
        best.sort(key=lambda t: t[0])
        if not improved:
            break
    return best[:keep] or [(float("inf"), state.positions())]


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


class SearchPlanner(Planner):
    name = "search"

    def __init__(self, scenario, seed=None, time_limit_s: float = 60.0, formation_rounds: int = 3,
                 search_moves: int = SEARCH_MOVES, node_limit: int = MILP_NODES) -> None:
        super().__init__(scenario, seed)
        self.time_limit_s = time_limit_s
        self.node_limit = node_limit
        self.formation_rounds = formation_rounds
        self.search_moves = search_moves

    def formations(self, state: SwarmState) -> list[dict[int, int]]:
        return [pos for _, pos in climb_formations(state, self.formation_rounds)]

    def decide(self, state: SwarmState) -> SlotPlan:
        if not state.requests:
            return SlotPlan(state.positions(), {})
        best, search_s = None, 0.0
        for pos in self.formations(state):
            p = place_at(state, pos, self.search_moves, self.node_limit, self.time_limit_s)
            search_s += p.search_s
            if best is None or (not p.feasible, p.total) < (not best[1].feasible, best[1].total):
                best = (pos, p)
        pos, p = best
        n = len(state.requests)
        info = {"milp_status": p.milp.status, "mean_s": p.total / n, "milp_nodes": p.milp.nodes,
                "polish_s": search_s}
        if p.milp.routes is not None:
            info["isolated_opt_s"] = p.milp.objective / n
        return SlotPlan(pos, p.routes, info=info)
