"""``greedy``: the paper's heuristic baseline, with the cost model's queues.

Paths are static (every UAV stays in its cell, so hot cells stay covered) and the layers are
placed by earliest-finish list scheduling: requests one by one in arrival order, each layer on
the UAV that finishes it soonest within the caps. ``greedy`` times each candidate with the cost
model's queues, served in order of readiness (:func:`planner.solvers.list_scheduling.ready_routes`);
``greedy-placed`` is the same heuristic with the queues booked in the order layers are placed
(:func:`planner.solvers.list_scheduling.greedy_routes`), an estimate that overstates a busy
source's radio and so keeps requests on it: shown beside the repaired one, so the learned
planners' lead is measured over a sound heuristic and the size of the repair is visible.
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner, Searched
from planner.solvers.list_scheduling import greedy_routes, ready_routes


class GreedyPlanner(Planner):
    name = "greedy"

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = state.positions()
        return SlotPlan(positions, ready_routes(state, positions))


class GreedyPlacedPlanner(Planner):
    """``greedy-placed``: greedy with the queues booked in placement order (see the module docstring)."""

    name = "greedy-placed"

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = state.positions()
        return SlotPlan(positions, greedy_routes(state, positions))


class GreedySearchPlanner(Searched, GreedyPlanner):
    """``greedy+search``: greedy's plan polished by the shared queue-aware search (same move budget)."""

    name = "greedy+search"
