"""``search``: the best plan this machine's searches find (a heuristic, not an optimum).

Formation: a hill climb over legal formations (move one UAV, swap two) from the current and a
compact formation, scored by greedy placement (:func:`climb_formations`); the best two get the
placement step. Placement at given positions (:func:`place_at`): the flow MILP of
:mod:`planner.solvers.milp` (HiGHS, warm-started by the greedy routes) solves the paper's *isolated*
objective, then the queue-aware local search (:mod:`planner.solvers.local_search`) polishes the MILP's and
greedy's plans on the *queued* objective the runtime shows. Every budget is a count (formation
rounds, MILP nodes, evaluated moves), so a seeded run gives the same plan on any machine.

Queued latency is what it optimises and no method here proves a queued optimum; ``best-known``
(:mod:`planner.planners.best_known`) is the reference with a proven bound. ``info``: ``milp_status``
and the MILP's isolated optimum at the chosen formation (``isolated_opt_s``).
This planner was called ``optimal`` until its name was found to promise more than it does.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner
from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES
from planner.solvers.formation_climb import climb_formations
from planner.solvers.placement import place_at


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
