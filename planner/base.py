"""The one planner interface the runtime, the evaluation and the benchmarks use.

A planner sees a :class:`~splitinfer.plan.SwarmState` for one slot (roster, device kinds,
positions, hot cells, this slot's requests) and returns a :class:`~splitinfer.plan.SlotPlan`:
each UAV's cell for the slot and the UAV for every layer of every request. Every planner scores
its options with :func:`splitinfer.plan.evaluate` or the functions behind it, the same cost
model the runtime's predictions use.
"""
from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod

from splitinfer.config import Scenario
from splitinfer.errors import UserError
from splitinfer.plan import SlotPlan, SwarmState

#: planner name -> "module:Class"; modules load on first use.
PLANNERS = {
    "greedy": "planner.greedy:GreedyPlanner",
    "random": "planner.random_planner:RandomPlanner",
    "static": "planner.static:StaticPlanner",
    "optimal": "planner.optimal:OptimalPlanner",
    "ppo": "planner.learned:PPOPlanner",
    "a2c": "planner.learned:A2CPlanner",
    "ppo-raw": "planner.learned:PPORawPlanner",  # the policy's plan without the queue-aware polish
    "a2c-raw": "planner.learned:A2CRawPlanner",
}


class Planner(ABC):
    """Base class: subclasses implement :meth:`decide`; :meth:`plan` times and labels it."""

    name: str = "base"

    def __init__(self, scenario: Scenario, seed: int | None = None) -> None:
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else seed

    def plan(self, state: SwarmState) -> SlotPlan:
        start = time.perf_counter()
        plan = self.decide(state)
        plan.planner = self.name
        plan.decision_s = time.perf_counter() - start
        return plan

    @abstractmethod
    def decide(self, state: SwarmState) -> SlotPlan:
        """Positions for this slot and a route (UAV per layer) for each of its requests."""


def make_planner(name: str, scenario: Scenario, **kwargs) -> Planner:
    """A planner by name, as ``--planner`` gives it."""
    if name not in PLANNERS:
        raise UserError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")
    module_name, _, cls_name = PLANNERS[name].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise UserError(f"planner {name!r} is not available in this build") from None
        raise
    return getattr(module, cls_name)(scenario, **kwargs)


def default_planner(scenario: Scenario) -> str:
    """``"ppo"`` when a bundled PPO policy fits ``scenario`` (same signature), else ``"greedy"``."""
    from planner.policy_io import find_bundled

    return "ppo" if find_bundled("ppo", scenario) is not None else "greedy"
