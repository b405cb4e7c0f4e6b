"""Constraint respect of a plan, per step and per request, independent of how it was made.

A *step* is one decision of the paper's MDP: a UAV's cell for the slot, or one layer's UAV.
A layer step respects 8a-8b if the UAV still had the memory and compute for it when its request
was placed (requests in arrival order); a cell step respects 8f-8g if no earlier UAV took the
cell, and the formation respects 8h if it covers every hot cell. A *request* respects the
constraints if all its layer steps do and the slot's formation is legal: the paper's "accuracy".
"""
from __future__ import annotations

from dataclasses import dataclass

from splitinfer.core.plan import SlotPlan, SwarmState, in_fifo_order

from planner.solvers.formations import legal, reachable
from planner.solvers.resources import Ledger


@dataclass
class Respect:
    steps_ok: int
    steps: int
    requests_ok: int
    requests: int
    hot_covered: bool

    def __add__(self, other: "Respect") -> "Respect":
        return Respect(self.steps_ok + other.steps_ok, self.steps + other.steps,
                       self.requests_ok + other.requests_ok, self.requests + other.requests,
                       self.hot_covered and other.hot_covered)


def respect(state: SwarmState, plan: SlotPlan) -> Respect:
    steps_ok = steps = 0
    taken: set[int] = set()
    for u in state.uav_ids:
        cell = plan.positions.get(u)
        ok = cell is not None and state.grid.contains(cell) and cell not in taken and reachable(state, u, cell)
        steps_ok += ok
        steps += 1
        if cell is not None:
            taken.add(cell)
    formation_ok = legal(state, plan.positions)
    hot_covered = all(h in taken for h in state.hot_cells)
    ledger = Ledger(state)
    req_ok = 0
    ids = set(state.uav_ids)
    for req in in_fifo_order(state.requests):
        route = plan.routes.get(req.request_id, ())
        good = len(route) == state.profile.n_layers
        for j, u in enumerate(route, start=1):
            fits = u in ids and ledger.fits(u, j)
            steps_ok += fits
            steps += 1
            good &= fits
            if u in ids:
                ledger.take(u, j)
        req_ok += good and formation_ok
    return Respect(steps_ok, steps, req_ok, len(state.requests), hot_covered)
