"""``optimal``: the best plan this machine can find, with a proven lower bound beside it.

Placement for given positions:
- instances small enough to list (formations x routes <= ``enumerate_limit``) are solved by
  exhaustive enumeration on the runtime's FIFO-queued latency: exact;
- otherwise the flow MILP of :mod:`planner.exact` (HiGHS, warm-started by the greedy routes)
  solves the paper's isolated objective exactly, and a queue-aware local search
  (:mod:`planner.search`) polishes the MILP's and greedy's plans on the queued objective.
Formation: a hill climb over legal formations (move one UAV, swap two) from the current and a
compact formation, scored by greedy placement; the best two formations get the exact step.

Every request's queued latency is at least its isolated latency, so the MILP's dual bound is a
lower bound on the mean queued latency at the chosen formation (``bound_s``), and the MILP with
every link at the best rate the grid allows bounds every formation (``global_bound_s``).
``info["gap"]`` = (mean - bound) / mean; ``info["status"]`` says "exact" only when enumeration
proved it, "milp_optimal"/"time_limit" otherwise. Nothing is approximated silently.
"""
from __future__ import annotations

import math

from splitinfer.plan import SlotPlan, SwarmState

from planner.base import Planner
from planner.exact import MILP_NODES, best_rate_fn, solve_placement
from planner.formation import all_formations, compact_formation, legal, neighbours
from planner.greedy import greedy_routes
from planner.search import SEARCH_MOVES, QueuedScorer, count_routes, enumerate_routes, improve


class OptimalPlanner(Planner):
    name = "optimal"

    def __init__(self, scenario, seed=None, time_limit_s: float = 60.0, enumerate_limit: int = 50_000,
                 formation_rounds: int = 3, search_moves: int = SEARCH_MOVES, global_bound: bool = True,
                 node_limit: int = MILP_NODES) -> None:
        super().__init__(scenario, seed)
        self.time_limit_s = time_limit_s
        self.node_limit = node_limit
        self.enumerate_limit = enumerate_limit
        self.formation_rounds = formation_rounds
        self.search_moves = search_moves
        self.global_bound = global_bound

    def decide(self, state: SwarmState) -> SlotPlan:
        if not state.requests:
            return SlotPlan(state.positions(), {}, info={"status": "exact", "bound_s": 0.0, "gap": 0.0})
        per_formation = count_routes(state)
        if per_formation <= self.enumerate_limit:
            forms = all_formations(state, self.enumerate_limit // per_formation)
            if forms is not None:
                return self._enumerate(state, forms)
        return self._milp(state)

    # -- exhaustive ----------------------------------------------------------------------
    def _enumerate(self, state: SwarmState, forms: list[dict[int, int]]) -> SlotPlan:
        best = (math.inf, None, None)
        for pos in forms:
            routes, total = enumerate_routes(QueuedScorer(state, pos))
            if routes is not None and total < best[0]:
                best = (total, pos, routes)
        total, pos, routes = best
        n = len(state.requests)
        if routes is None:  # nothing fits: fall back to greedy and say so
            pos = state.positions()
            return SlotPlan(pos, greedy_routes(state, pos), info={"status": "infeasible", "gap": math.inf})
        return SlotPlan(pos, routes, info={"status": "exact", "mean_s": total / n, "bound_s": total / n,
                                           "global_bound_s": total / n, "gap": 0.0,
                                           "formations": len(forms)})

    # -- MILP + search --------------------------------------------------------------------
    def _formations(self, state: SwarmState) -> list[tuple[float, dict[int, int]]]:
        def score(pos):
            return QueuedScorer(state, pos).total(greedy_routes(state, pos))

        seen: dict[tuple, float] = {}
        starts = [state.positions(), compact_formation(state)]
        frontier = []
        for pos in starts:
            if legal(state, pos):
                key = tuple(sorted(pos.items()))
                if key not in seen:
                    seen[key] = score(pos)
                    frontier.append(pos)
        best = sorted(((seen[tuple(sorted(p.items()))], p) for p in frontier), key=lambda t: t[0])
        for _ in range(self.formation_rounds):
            cur_total, cur = best[0]
            improved = False
            for cand in neighbours(state, cur):
                key = tuple(sorted(cand.items()))
                if key in seen:
                    continue
                seen[key] = score(cand)
                best.append((seen[key], cand))
                if seen[key] < cur_total - 1e-12:
                    improved = True
            best.sort(key=lambda t: t[0])
            if not improved:
                break
        return best[:2]

    def _milp(self, state: SwarmState) -> SlotPlan:
        n = len(state.requests)
        best = None
        for _, pos in self._formations(state):
            scorer = QueuedScorer(state, pos)
            warm = greedy_routes(state, pos)
            exact = solve_placement(state, pos, time_limit_s=self.time_limit_s, node_limit=self.node_limit,
                                    warm=warm if scorer.feasible(warm) else None)
            starts = [r for r in (exact.routes, warm) if r is not None]
            cand = []
            for routes in starts:
                cand.append(improve(scorer, routes, moves=self.search_moves))
            routes, total = min(cand, key=lambda t: (not scorer.feasible(t[0]), t[1]))
            entry = (not scorer.feasible(routes), total, pos, routes, exact)
            if best is None or entry[:2] < best[:2]:
                best = entry
        infeasible, total, pos, routes, exact = best
        mean = total / n
        bound = exact.bound / n
        info = {"status": "infeasible" if exact.routes is None else
                ("milp_optimal" if exact.status == "optimal" else "time_limit"),
                "mean_s": mean, "bound_s": bound, "gap": (mean - bound) / mean if mean > 0 else 0.0,
                "isolated_opt_s": exact.objective / n, "milp_gap": exact.gap, "milp_s": exact.seconds}
        if self.global_bound:
            g = solve_placement(state, pos, time_limit_s=self.time_limit_s, node_limit=self.node_limit,
                                rate=best_rate_fn(state))
            info["global_bound_s"] = g.bound / n
        return SlotPlan(pos, routes, info=info)
