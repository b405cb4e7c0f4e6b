"""The one planner interface the runtime, the evaluation and the benchmarks use.

A planner sees a :class:`~splitinfer.core.plan.SwarmState` for one slot (roster, device kinds,
positions, hot cells, this slot's requests) and returns a :class:`~splitinfer.core.plan.SlotPlan`:
each UAV's cell for the slot and the UAV for every layer of every request. Every planner scores
its options with :func:`splitinfer.core.plan.evaluate` or the functions behind it, the same cost
model the runtime's predictions use.
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod

from splitinfer.core.config import Scenario
from splitinfer.core.plan import SlotPlan, SwarmState

from planner.solvers.budgets import SEARCH_MOVES
from planner.solvers.local_search import polish


class Planner(ABC):
    """Base class: subclasses implement :meth:`decide`; :meth:`plan` times and labels it."""

    name: str = "base"

    def __init__(self, scenario: Scenario, seed: int | None = None) -> None:
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else seed

    def plan(self, state: SwarmState) -> SlotPlan:
        start = time.perf_counter()
        plan = self.decide(state)
        if not isinstance(plan, SlotPlan):  # refused as it is (planner.evaluation.refusal), not timed
            return plan
        plan.planner = self.name
        plan.decision_s = time.perf_counter() - start
        return plan

    @abstractmethod
    def decide(self, state: SwarmState) -> SlotPlan:
        """Positions for this slot and a route (UAV per layer) for each of its requests."""


class Searched:
    """Mixin for a planner's ``+search`` twin: its plan, then :func:`~planner.solvers.local_search.polish`
    with ``polish_moves``."""

    def __init__(self, scenario, seed=None, polish_moves: int = SEARCH_MOVES, **kwargs) -> None:
        super().__init__(scenario, seed, **kwargs)
        self.polish_moves = polish_moves

    def decide(self, state: SwarmState) -> SlotPlan:
        plan = super().decide(state)
        plan, extra = polish(state, plan, self.polish_moves)
        plan.info.update(extra)
        return plan
