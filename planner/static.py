"""``static``: OULD (Jouhari et al.), paths fixed at start and the placement optimised for them.

The UAVs hold the cells they start the run in (which cover the hot cells), so the trajectory is
never optimised; the placement for those positions is the best :class:`OptimalPlanner` finds
(exact MILP on the paper's objective, queue-aware polish), bound and gap included.
"""
from __future__ import annotations

from splitinfer.plan import SlotPlan, SwarmState

from planner.optimal import OptimalPlanner


class StaticPlanner(OptimalPlanner):
    name = "static"

    def __init__(self, scenario, seed=None, **kwargs) -> None:
        kwargs.setdefault("global_bound", False)
        super().__init__(scenario, seed, formation_rounds=0, **kwargs)

    def _formations(self, state: SwarmState):
        return [(0.0, state.positions())]

    def decide(self, state: SwarmState) -> SlotPlan:
        if not state.requests:
            return SlotPlan(state.positions(), {})
        return self._milp(state)
