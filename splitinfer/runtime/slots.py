"""The slot loop: plan each slot, predict it, enter it, inject its requests.

Per slot t: UAVs that rejoined since the last slot are admitted; the planner gets a
:class:`~splitinfer.core.plan.SwarmState` (roster, positions chosen for slot t-1, hot cells, the
slot's requests) and returns a :class:`~splitinfer.core.plan.SlotPlan`. A plan the swarm
cannot fly (:mod:`planner.evaluation.refusal`: a cell taken twice, a UAV over its memory, a
request without a route, ...) is refused: the slot's requests fail with the one-line reason,
the UAVs stay where they were and the next slot follows. Otherwise
:func:`splitinfer.core.plan.evaluate` predicts every request's latency (FIFO queueing, the one
cost model) and the hooks see all three (``planned``); workers learn the slot's positions and
the layers to hold (:mod:`splitinfer.runtime.entry`, refusing over-budget sets); requests whose
UAVs refused or left fail at once, the rest go to the clock's injector
(:mod:`splitinfer.runtime.injectors`). Under ``--time-dilation auto`` F is chosen from the first
planned slot with requests.

:class:`SlotLoop` owns nothing between runs: each :meth:`SlotLoop.run` keeps the positions it
carries from slot to slot and returns when each slot started.
"""
from __future__ import annotations

import dataclasses
import time


def planned(planner, scenario, state, t: int, hooks):
    """The planner's plan for slot ``t``; with UAVs missing, greedy's when the planner cannot plan
    that many. What a planner raised on the full roster is returned in the plan's place, so that
    the slot is refused with it (:func:`planner.evaluation.refusal.refusal`) and the run goes on."""
    from planner.evaluation.refusal import attempt
    from planner.planners.registry import make_planner

    plan = attempt(planner, state)
    if not isinstance(plan, Exception) or len(state.uavs) == scenario.uavs:
        return plan
    hooks.phase(f"slot {t + 1}: planner {planner.name} cannot plan {len(state.uavs)} of "
                f"{scenario.uavs} UAVs ({type(plan).__name__}); greedy plans this slot")
    return make_planner("greedy", scenario).plan(state)


class SlotLoop:
    """Run a workload's slots one after another."""

    def __init__(self, membership, entry, records, assets, dilation, clocks, wall, virtual, hooks) -> None:
        self._membership = membership
        self._entry = entry
        self._records = records
        self._assets = assets
        self._dilation = dilation
        self._clocks = clocks  # measured for --time-dilation auto
        self._wall = wall  # the injector of each clock
        self._virtual = virtual
        self._hooks = hooks

    def run(self, scenario, planner, workload, issue: str = "at_offset", since: float | None = None) -> list[float]:
        """Every slot of ``workload`` with ``planner``; when each slot started, in seconds after
        ``since`` (the faults' clock; None: the first slot's start)."""
        from planner.evaluation.refusal import refusal
        from splitinfer.core.plan import SwarmState, UavState, evaluate

        s, records, membership, hooks = scenario, self._records, self._membership, self._hooks
        positions = dict(workload.start_cells)
        dilation_chosen = False
        base = since if since is not None else time.monotonic()
        starts = []
        for t in range(s.slots):
            starts.append(round(time.monotonic() - base, 4))
            membership.admit_joiners()
            alive = membership.alive()
            reqs = workload.slot_requests(t)
            hooks.slot(t, s.slots, len(reqs))
            if not alive:
                for r in reqs:
                    records.fail(records.add(r, t, None, None, self._assets.label(r.image)),
                                 f"slot {t + 1}: no UAV left in the swarm")
                continue
            # a request whose camera UAV is gone is captured by the living UAV with the lowest id
            reqs = tuple(r if r.source in alive else dataclasses.replace(r, source=alive[0]) for r in reqs)
            uavs = tuple(UavState(u, membership.kind(u), positions[u]) for u in alive)
            state = SwarmState(s, self._assets.profile, t, uavs, tuple(workload.hot_cells), reqs)
            plan = planned(planner, s, state, t, hooks)
            why = refusal(state, plan)
            if why is not None:  # the swarm cannot fly it: the slot's requests fail, the run goes on
                reason = f"slot {t + 1}: plan refused: {why}"
                hooks.phase(reason)
                records.refuse(t, why.kind, reason)
                for r in reqs:
                    records.fail(records.add(r, t, None, None, self._assets.label(r.image)), reason)
                continue
            cost = evaluate(state, plan)
            hooks.planned(t, state, plan, cost)
            for r in reqs:
                records.add(r, t, plan, cost.requests[r.request_id], self._assets.label(r.image))
            if reqs and not dilation_chosen:  # --time-dilation auto: from the first planned stages
                self._dilation.choose(state, plan, s.clock, self._clocks)
                dilation_chosen = True
            refused = self._entry.enter(t, plan, reqs, s, self._dilation.factor)
            records.log_slot(state, plan, self._entry.answers())
            runnable = []
            for r in reqs:
                rec = records[r.request_id]
                # rec, not r: a recovery while the slot was entered may have moved its camera or route
                blocked = [u for u in dict.fromkeys([rec.source, *rec.route]) if u in refused or membership.is_lost(u)]
                if blocked:
                    u = blocked[0]
                    records.fail(rec, refused.get(u, f"UAV {u} left the swarm before slot {t + 1}'s requests started"))
                else:
                    runnable.append(r)
            injector = self._virtual if s.clock == "virtual" else self._wall
            injector.inject(runnable, one_at_a_time=issue == "on_completion")
            positions.update(plan.positions)  # a lost UAV keeps its last cell, where it may rejoin
        return starts
