"""``static`` and ``static+search``: OULD (Jouhari et al.), paths fixed at start, placement optimised.

The UAVs hold the cells they start the run in (which cover the hot cells), so the trajectory is
never optimised. ``static`` places each slot's layers by the flow MILP of :mod:`planner.solvers.milp`
(exact for the paper's isolated latency, warm-started by greedy); ``static+search`` also runs
the queue-aware local search on the MILP's and greedy's plans (:func:`planner.solvers.placement.place_at`)
with the same move budget every searching planner gets.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner
from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES
from planner.solvers.list_scheduling import greedy_routes
from planner.solvers.placement import place_at


class StaticPlanner(Planner):
    name = "static"
    searched = False

    def __init__(self, scenario, seed=None, time_limit_s: float = 60.0, node_limit: int = MILP_NODES,
                 search_moves: int = SEARCH_MOVES) -> None:
        super().__init__(scenario, seed)
        self.time_limit_s = time_limit_s
        self.node_limit = node_limit
        self.search_moves = search_moves if self.searched else 0

    def decide(self, state: SwarmState) -> SlotPlan:
        pos = state.positions()
        if not state.requests:
            return SlotPlan(pos, {})
        if not self.searched:
            from planner.solvers.milp import solve_placement

            from planner.solvers.scoring import QueuedScorer

            warm = greedy_routes(state, pos)
            milp = solve_placement(state, pos, time_limit_s=self.time_limit_s, node_limit=self.node_limit,
                                   warm=warm if QueuedScorer(state, pos).feasible(warm) else None)
            return SlotPlan(pos, milp.routes if milp.routes is not None else warm, info={"milp_status": milp.status})
        p = place_at(state, pos, self.search_moves, self.node_limit, self.time_limit_s)
        return SlotPlan(pos, p.routes, info={"milp_status": p.milp.status, "polish_s": p.search_s})


class StaticSearchPlanner(StaticPlanner):
    name = "static+search"
    searched = True
