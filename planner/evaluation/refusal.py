"""Which plans a swarm refuses to fly, and why, in one line.

A slot's plan is refused when the swarm cannot carry it out: it does not give every roster UAV
one cell (``positions``), puts a UAV outside the grid (``grid``) or two UAVs in one cell
(``shared_cell``), moves a UAV further than it flies in a slot (``mobility``), leaves a request
without a route of one roster UAV per layer (``route``), or has a UAV hold more weights than its
memory (``memory``); or it is no plan at all (``plan``: not a SlotPlan, cells and UAVs that
are not numbers, or the planner raised instead). The runtime then fails the slot's requests
with the reason and goes on to the next slot; ``plan`` counts such slots per planner.

Two constraints are costs rather than refusals, as they are for the built-in planners when a
slot is overloaded or a UAV has left: a UAV over its per-slot compute cap (8b) runs late, its
queue grows and the measured latency shows it; a hot cell left uncovered (8h) goes unwatched.
Both are counted by ``plan``'s constraint respect ("ok").
"""
from __future__ import annotations

from splitinfer.core.plan import SlotPlan, SwarmState, Violation, memory_use, violations
from splitinfer.core.report import human_bytes

#: the violation kinds (:class:`splitinfer.core.plan.Violation`) a plan is refused for
REFUSED = ("plan", "positions", "grid", "shared_cell", "mobility", "route", "memory")


def _shared_cell(state: SwarmState, plan: SlotPlan) -> str:
    by_cell: dict[int, list[int]] = {}
    for u, c in sorted(plan.positions.items()):
        by_cell.setdefault(c, []).append(u)
    cell, uavs = next((c, us) for c, us in by_cell.items() if len(us) > 1)
    return f"UAVs {', '.join(map(str, uavs))} share cell {cell}"


def _memory(state: SwarmState, plan: SlotPlan) -> str:
    used = memory_use(state, plan.routes)
    uav = next(u for u in sorted(used) if used[u] > state.kind(u).memory_bytes)
    return f"UAV {uav} holds {human_bytes(used[uav])} of layers, cap {human_bytes(state.kind(uav).memory_bytes)}"


#: kind -> the reason in the swarm's words (the others read as the cost model words them)
WORDING = {"shared_cell": _shared_cell, "memory": _memory}


def refused_for(violations_found) -> Violation | None:
    """The violation among ``violations_found`` (a :class:`~splitinfer.core.plan.PlanCost`'s) the
    plan was refused for, if any."""
    return next((v for v in violations_found if v.kind in REFUSED), None)


def attempt(planner, state: SwarmState):
    """``planner``'s plan of ``state``, or what it raised instead: :func:`refusal` refuses the
    latter as it refuses a plan the swarm cannot fly, and the run goes on."""
    try:
        return planner.plan(state)
    except Exception as exc:  # a planner of one's own may raise anything
        return exc


def refusal(state: SwarmState, plan: SlotPlan) -> Violation | None:
    """Why the swarm refuses ``plan`` for ``state``'s slot (the first refused violation, as one
    line; its ``kind`` says which), or None when it can fly it."""
    if isinstance(plan, Exception):  # what the planner raised instead (attempt)
        said = str(plan).strip().splitlines()[0][:200] if str(plan).strip() else ""
        return Violation("plan", f"the planner raised {type(plan).__name__}" + (f": {said}" if said else ""))
    if not isinstance(plan, SlotPlan):
        return Violation("plan", f"the planner returned {type(plan).__name__}, not a SlotPlan")
    try:
        found = violations(state, plan)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:  # cells or UAVs that are not numbers
        return Violation("plan", f"the plan cannot be read ({type(exc).__name__}: {exc})")
    for v in found:
        if v.kind in REFUSED:
            text = WORDING[v.kind](state, plan) if v.kind in WORDING else str(v)
            return Violation(v.kind, text)
    return None
