"""Slot states to plan: a seeded run of the scenario's workload, or random slots for training.

:func:`run_planner` plays one seeded run (``scenario.slots`` slots of the workload) with one
planner, each slot starting from the positions the planner chose for the previous one, as the
runtime does. :func:`sample_slot` draws one random slot (hot cells, positions, requests and,
optionally, a changed roster) for the gym environment and for evaluation over many episodes.
"""
from __future__ import annotations


import numpy as np

from splitinfer.core.config import DEVICE_KINDS, Scenario, resolve_scenario
from splitinfer.core.costs import net_profile
from splitinfer.core.plan import PlanCost, Request, SlotPlan, SwarmState, UavState, evaluate
from splitinfer.core.workload import make_workload

from planner.evaluation.refusal import attempt, refusal
from planner.solvers.resources import packable


#: The episodes' workload where no scenario is given (the envs' keyword form, the any-swarm
#: trainer): 5 slots of 4 requests, the workload the bundled policies were trained on.
EPISODE_WORKLOAD = {"slots": 5, "requests": 20}


def scenario_or_default(scenario: Scenario | None, net: str, uavs: int) -> Scenario:
    """``scenario``, or ``net`` with ``uavs`` UAVs and :data:`EPISODE_WORKLOAD` (the envs' keyword form)."""
    if scenario is not None:
        return scenario
    return resolve_scenario(overrides={"net": net, "uavs": uavs, **EPISODE_WORKLOAD})


def run_planner(planner, scenario: Scenario) -> list[tuple[SwarmState, SlotPlan, PlanCost]]:
    """Every slot of the scenario's seeded workload, planned by ``planner`` and scored. A plan the
    swarm would refuse (:func:`planner.evaluation.refusal.refusal`) scores no request, its one
    violation saying why, and the UAVs stay where they were, as on the swarm."""
    w = make_workload(scenario, 1)
    cells = dict(w.start_cells)
    out = []
    for slot in range(scenario.slots):
        state = workload_state(scenario, w, slot, cells)
        plan = attempt(planner, state)
        why = refusal(state, plan)
        out.append((state, plan, PlanCost({}, [why]) if why is not None else evaluate(state, plan)))
        if why is None:
            cells = {u: plan.positions.get(u, cells[u]) for u in cells}
    return out


def workload_state(scenario: Scenario, w, slot: int, cells: dict[int, int]) -> SwarmState:
    """Slot ``slot`` of workload ``w`` with the UAVs in ``cells``."""
    kinds = scenario.device_kinds()
    return SwarmState(scenario, net_profile(scenario.net), slot,
                      tuple(UavState(u, kinds[u], cells[u]) for u in range(scenario.uavs)),
                      w.hot_cells, w.slot_requests(slot))


def workload_slot(scenario: Scenario, rng: np.random.Generator, seeds: tuple[int, int] = (10_000, 10**9)) -> SwarmState:
    """One slot as ``splitinfer plan`` plays them, from a workload seed drawn from ``seeds``
    (lo..hi-1; by default far from the seeds the tables and tests report), UAVs at the start cells."""
    from dataclasses import replace

    s = replace(scenario, seed=int(rng.integers(*seeds)))
    w = make_workload(s, 1)
    return workload_state(s, w, int(rng.integers(0, s.slots)), dict(w.start_cells))


def sample_slot(scenario: Scenario, rng: np.random.Generator, max_requests: int | None = None,
                roster: tuple[int, int] | None = None, feasible: bool = True) -> SwarmState:
    """One random slot: hot cells, distinct start cells covering them, requests in the slot.

    ``roster=(lo, hi)`` draws the number of UAVs from lo..hi (UAVs joining or leaving; ids are
    then not contiguous); the device kinds follow the scenario's mix. With ``feasible`` the
    request count is lowered until the slot can be served within the caps.
    """
    profile = net_profile(scenario.net)
    n_cells = scenario.grid.rows * scenario.grid.cols
    n = scenario.uavs if roster is None else int(rng.integers(roster[0], roster[1] + 1))
    n = max(n, scenario.n_hot_cells if not scenario.hot_cells else len(scenario.hot_cells), 1)
    pool = np.arange(max(n, scenario.uavs) + 3)
    ids = sorted(int(i) for i in (rng.choice(pool, size=n, replace=False) if roster else range(n)))
    mix = scenario.devices
    uav_kinds = {u: DEVICE_KINDS[mix[u % len(mix)]] for u in ids}
    hot = scenario.hot_cells or tuple(sorted(int(c) for c in rng.choice(n_cells, scenario.n_hot_cells, replace=False)))
    others = [int(c) for c in rng.permutation(n_cells) if c not in hot]
    start = list(hot) + others[: n - len(hot)]
    rng.shuffle(start)
    uavs = tuple(UavState(u, uav_kinds[u], start[k]) for k, u in enumerate(ids))
    mean = scenario.requests / scenario.slots
    k = int(rng.poisson(mean)) if max_requests is None else int(rng.integers(1, max_requests + 1))
    k = max(k, 1)
    while True:
        offsets = np.sort(rng.uniform(0, scenario.slot_s, size=k))
        reqs = tuple(Request(r, int(ids[rng.integers(len(ids))]), 0, float(t), 0) for r, t in enumerate(offsets))
        state = SwarmState(scenario, profile, 0, uavs, tuple(hot), reqs)
        if not feasible or k == 1 or packable(state):
            return state
        k -= 1
