"""A planner that breaks the swarm's constraints on purpose, on the slots :data:`BROKEN` names.

Greedy's plan, except: on slot 1 two UAVs share a cell, on slot 2 every layer of every request
runs on UAV 0 (over its memory on a swarm of small devices), on slot 4 the last request has no
route. A test loads it by ``--planner broken:BrokenPlanner`` with this folder on PYTHONPATH.
:class:`RaisingPlanner` raises instead of planning slot :data:`RAISES`, :class:`NoPlanPlanner`
returns None there.
"""
from planner.planners.greedy import GreedyPlanner

#: slot -> the constraint its plan breaks
BROKEN = {1: "shared_cell", 2: "memory", 4: "route"}


class BrokenPlanner(GreedyPlanner):
    name = "broken"

    def decide(self, state):
        plan = super().decide(state)
        kind = BROKEN.get(state.slot)
        if kind == "shared_cell":
            first, *others = sorted(plan.positions)
            plan.positions[others[0]] = plan.positions[first]
        elif kind == "memory":
            plan.routes = {rid: (0,) * len(route) for rid, route in plan.routes.items()}
        elif kind == "route":
            plan.routes.pop(max(plan.routes))
        return plan


#: the slot RaisingPlanner raises on and NoPlanPlanner returns no plan for
RAISES = 2


class RaisingPlanner(GreedyPlanner):
    name = "raising"

    def decide(self, state):
        if state.slot == RAISES:
            raise ValueError("no plan for this slot")
        return super().decide(state)


class NoPlanPlanner(GreedyPlanner):
    name = "no-plan"

    def decide(self, state):
        return None if state.slot == RAISES else super().decide(state)
