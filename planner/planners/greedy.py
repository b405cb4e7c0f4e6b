"""``greedy``: the paper's heuristic baseline.

Paths are static (every UAV stays in its cell, so hot cells stay covered) and the layers are
placed by earliest-finish list scheduling (:func:`planner.solvers.list_scheduling.greedy_routes`):
requests one by one in arrival order, each layer on the UAV that finishes it soonest within the caps.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner, Searched
from planner.solvers.list_scheduling import greedy_routes


class GreedyPlanner(Planner):
    name = "greedy"

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = state.positions()
        return SlotPlan(positions, greedy_routes(state, positions))


class GreedySearchPlanner(Searched, GreedyPlanner):
    """``greedy+search``: greedy's plan polished by the shared queue-aware search (same move budget)."""

    name = "greedy+search"
