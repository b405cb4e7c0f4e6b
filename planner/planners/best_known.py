"""``best-known``: the reference, the proven optimum where the slot is small enough to list,
else the best known plan with a proven lower bound. Only the first kind of slot is exact.

- **Exact** (``status == "exact"``): when every legal formation times every placement is at
  most ``enumerate_limit`` plans (50,000 by default: in practice one or two requests of LeNet),
  all of them are scored on the runtime's FIFO-queued latency
  (:func:`planner.solvers.enumeration.enumerate_routes`) and the least is returned: the queued
  optimum, which is then also the slot's bound.
- **Best known** (``status == "best known"``): otherwise the plan is the best the searches find
  (:class:`planner.planners.search.SearchPlanner`, a heuristic), and ``bound_s`` is a proven lower bound on the
  mean queued latency of *every* plan for the slot, whatever formation it flies: queueing only
  adds delay, so a request's queued latency is at least its isolated latency, and the isolated
  optimum with every link at the best rate the grid allows (adjacent cells, no interference;
  rates only fall with distance) is at most the isolated optimum of any formation. It is the
  MILP's dual bound (:func:`planner.solvers.milp.solve_placement`), valid even where its node limit stops it.

``info``: ``status``, ``mean_s``, ``bound_s``, ``gap`` = (mean - bound) / mean, and
``free_bound_s``: a bound that holds whatever the slot's start positions were (equal to
``bound_s`` except in an exact slot under a mobility limit, where the legal formations depend
on where the UAVs start), so one bound serves every planner's run of the same seeded slots.
``relaxed_bound_s`` (exact slots only): the MILP relaxation's bound of the same slot, so that
how far the relaxation lies below the optimum is measured wherever the optimum is known.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner
from planner.planners.search import SearchPlanner
from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES
from planner.solvers.enumeration import count_routes, enumerate_routes
from planner.solvers.formations import all_formations
from planner.solvers.milp import best_rate_fn, solve_placement
from planner.solvers.scoring import QueuedScorer


def free_bound_s(state: SwarmState, node_limit: int = MILP_NODES, time_limit_s: float = 60.0) -> float:
    """Lower bound on the mean queued latency of any plan of ``state``'s requests, any formation."""
    if not state.requests:
        return 0.0
    res = solve_placement(state, state.positions(), time_limit_s=time_limit_s, node_limit=node_limit,
                          rate=best_rate_fn(state))
    return res.bound / len(state.requests)


class BestKnownPlanner(Planner):
    name = "best-known"

    def __init__(self, scenario, seed=None, enumerate_limit: int = 50_000, time_limit_s: float = 60.0,
                 node_limit: int = MILP_NODES, search_moves: int = SEARCH_MOVES) -> None:
        super().__init__(scenario, seed)
        self.enumerate_limit = enumerate_limit
        self.node_limit = node_limit
        self.time_limit_s = time_limit_s
        self.fallback = SearchPlanner(scenario, seed, time_limit_s=time_limit_s, node_limit=node_limit,
                                      search_moves=search_moves)

    def decide(self, state: SwarmState) -> SlotPlan:
        if not state.requests:
            return SlotPlan(state.positions(), {}, info={"status": "exact", "mean_s": 0.0, "bound_s": 0.0,
                                                         "free_bound_s": 0.0, "gap": 0.0})
        n = len(state.requests)
        per_formation = count_routes(state)
        forms = all_formations(state, self.enumerate_limit // per_formation) if per_formation <= self.enumerate_limit else None
        if forms:
            best = None
            for pos in forms:
                routes, total = enumerate_routes(QueuedScorer(state, pos))
                if routes is not None and (best is None or total < best[0]):
                    best = (total, pos, routes)
            if best is not None:
                total, pos, routes = best
                relaxed = self._bound(state)
                free = total / n if not state.scenario.mobility_cells else relaxed
                return SlotPlan(pos, routes, info={"status": "exact", "mean_s": total / n, "bound_s": total / n,
                                                   "free_bound_s": free, "relaxed_bound_s": relaxed, "gap": 0.0,
                                                   "formations": len(forms)})
        plan = self.fallback.decide(state)
        mean = QueuedScorer(state, plan.positions).total(plan.routes) / n
        bound = self._bound(state)
        plan.info.update({"status": "best known", "mean_s": mean, "bound_s": bound, "free_bound_s": bound,
                          "gap": (mean - bound) / mean if mean > 0 else 0.0})
        return plan

    def _bound(self, state: SwarmState) -> float:
        return free_bound_s(state, self.node_limit, self.time_limit_s)
