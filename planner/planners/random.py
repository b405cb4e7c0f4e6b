"""``random``: the paper's random baseline, random moves and a random feasible UAV per layer.

Each slot the UAVs take a uniformly random legal formation (one per cell, hot cells covered,
mobility limit); each layer of each request goes to a uniformly random UAV among those the
look-ahead allows, so the plan respects every constraint whenever the slot can be served.
"""
from __future__ import annotations

import numpy as np

from splitinfer.core.plan import SlotPlan, SwarmState, in_fifo_order

from planner.planners.base import Planner
from planner.planners.base import Searched
from planner.solvers.formations import random_formation
from planner.solvers.resources import Lookahead


class RandomPlanner(Planner):
    name = "random"

    def __init__(self, scenario, seed=None) -> None:
        super().__init__(scenario, seed)
        self.rng = np.random.default_rng([self.seed, 4242])

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = random_formation(state, self.rng)
        reqs = in_fifo_order(state.requests)
        look = Lookahead(state, len(reqs))
        routes = {}
        for req in reqs:
            route = []
            for _ in range(state.profile.n_layers):
                u = int(self.rng.choice(look.allowed()))
                look.take_next(u)
                route.append(u)
            routes[req.request_id] = tuple(route)
        return SlotPlan(positions, routes)


class RandomSearchPlanner(Searched, RandomPlanner):
    """``random+search``: the random plan polished by the shared queue-aware search (same move budget)."""

    name = "random+search"
