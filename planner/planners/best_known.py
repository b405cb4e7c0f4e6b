"""``best-known``: the reference, the proven optimum where it can be proven, else the best
known plan with a proven lower bound.

- **Exact** (``status == "exact"``), proven one of two ways (``proof``):
  ``"listed"``: every legal formation times every placement is at most ``enumerate_limit``
  plans (50,000 by default: in practice one or two requests of LeNet on a tiny swarm), all of
  them are scored on the runtime's FIFO-queued latency
  (:func:`planner.solvers.enumeration.enumerate_routes`) and the least is returned;
  ``"bound met"``: the best plan the searches found has a queued total within
  :data:`PROOF_TOLERANCE` (relative) of the slot's lower bound, so no plan is better.
- **Best known** (``status == "best known"``): otherwise the plan is the best the searches find
  (:class:`planner.planners.search.SearchPlanner`, a heuristic), and ``bound_s`` is a proven
  lower bound on the mean queued latency of *every* plan for the slot, whatever formation it
  flies (:func:`free_bound_s`): the larger of two bounds, each with every link at the best rate
  the grid allows (adjacent cells, no interference; rates only fall with distance):
  the MILP's dual bound on the isolated optimum under the compute and memory caps
  (:func:`planner.solvers.milp.solve_placement`, valid even where its node limit stops it;
  queueing only adds delay), and the queue bound at the capture UAVs
  (:func:`planner.solvers.queue_bound.queue_bound`: the requests one UAV captures share its
  compute and radio until they leave it, solved exactly per chunk of requests).

``info``: ``status``, ``proof`` (exact slots), ``mean_s``, ``bound_s``, ``gap`` = (mean - bound) / mean,
``milp_bound_s`` and ``queue_bound_s`` (the two bounds), and ``free_bound_s``: a bound that holds
whatever the slot's start positions were (equal to ``bound_s`` except in a listed slot under a
mobility limit, where the legal formations depend on where the UAVs start), so one bound serves
every planner's run of the same seeded slots. ``relaxed_bound_s`` (listed slots only): the bound
of the same slot, so that how far it lies below the optimum is measured wherever that is known.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner
from planner.planners.search import SearchPlanner
from planner.solvers.budgets import MILP_NODES, QUEUE_SCHEDULES, SEARCH_MOVES
from planner.solvers.enumeration import count_routes, enumerate_routes
from planner.solvers.formations import all_formations
from planner.solvers.milp import best_rate_bps, best_rate_fn, solve_placement
from planner.solvers.queue_bound import queue_bound
from planner.solvers.scoring import QueuedScorer

#: relative slack within which a plan's queued total meeting the bound proves it optimal
PROOF_TOLERANCE = 1e-9


def bounds_s(state: SwarmState, node_limit: int = MILP_NODES, time_limit_s: float = 60.0,
             queue_schedules: int = QUEUE_SCHEDULES) -> dict[str, float]:
    """The two lower bounds on the mean queued latency of any plan of ``state``'s requests, any
    formation: ``milp_bound_s`` (isolated, under the caps) and ``queue_bound_s`` (capture queues)."""
    if not state.requests:
        return {"milp_bound_s": 0.0, "queue_bound_s": 0.0}
    res = solve_placement(state, state.positions(), time_limit_s=time_limit_s, node_limit=node_limit,
                          rate=best_rate_fn(state))
    n = len(state.requests)
    return {"milp_bound_s": res.bound / n,
            "queue_bound_s": queue_bound(state, best_rate_bps(state), queue_schedules) / n}


def free_bound_s(state: SwarmState, node_limit: int = MILP_NODES, time_limit_s: float = 60.0,
                 queue_schedules: int = QUEUE_SCHEDULES) -> float:
    """Lower bound on the mean queued latency of any plan of ``state``'s requests, any formation."""
    return max(bounds_s(state, node_limit, time_limit_s, queue_schedules).values())


class BestKnownPlanner(Planner):
    name = "best-known"

    def __init__(self, scenario, seed=None, enumerate_limit: int = 50_000, time_limit_s: float = 60.0,
                 node_limit: int = MILP_NODES, search_moves: int = SEARCH_MOVES,
                 queue_schedules: int = QUEUE_SCHEDULES, formation_rounds: int = 3) -> None:
        super().__init__(scenario, seed)
        self.queue_schedules = queue_schedules
        self.enumerate_limit = enumerate_limit
        self.node_limit = node_limit
        self.time_limit_s = time_limit_s
        self.fallback = SearchPlanner(scenario, seed, time_limit_s=time_limit_s, node_limit=node_limit,
                                      search_moves=search_moves, formation_rounds=formation_rounds)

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
                parts = self._bounds(state)
                relaxed = max(parts.values())
                free = total / n if not state.scenario.mobility_cells else relaxed
                return SlotPlan(pos, routes, info={"status": "exact", "proof": "listed", "mean_s": total / n,
                                                   "bound_s": total / n, "free_bound_s": free,
                                                   "relaxed_bound_s": relaxed, "gap": 0.0,
                                                   "formations": len(forms), **parts})
        plan = self.fallback.decide(state)
        mean = QueuedScorer(state, plan.positions).total(plan.routes) / n
        parts = self._bounds(state)
        proven_bound = max(parts.values())
        proven = mean <= proven_bound * (1.0 + PROOF_TOLERANCE)
        bound = min(proven_bound, mean)  # where the plan meets the bound, rounding never lifts it above
        plan.info.update({"status": "exact" if proven else "best known", "mean_s": mean, "bound_s": bound,
                          "free_bound_s": bound, "gap": max(0.0, (mean - bound) / mean) if mean > 0 else 0.0,
                          **({"proof": "bound met"} if proven else {}), **parts})
        return plan

    def _bounds(self, state: SwarmState) -> dict[str, float]:
        return bounds_s(state, self.node_limit, self.time_limit_s, self.queue_schedules)
