"""The lower bounds of ``best-known``: below every plan's queued total, tighter than the isolated one."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from splitinfer.core.config import resolve_scenario
from splitinfer.core.costs import net_profile
from splitinfer.core.plan import Request, SlotPlan, SwarmState, UavState, evaluate, violations

from planner.evaluation.episodes import run_planner
from planner.planners.best_known import bounds_s, free_bound_s
from planner.planners.registry import make_planner
from planner.solvers.formations import all_formations
from planner.solvers.milp import best_rate_bps
from planner.solvers.queue_bound import chunk_optimum, queue_bound
from planner.solvers.scoring import QueuedScorer


def random_slot(rng, n_requests):
    """2 LeNet UAVs of random kinds on a 2x2 grid, requests close together from random sources."""
    s = resolve_scenario(overrides={"net": "lenet", "uavs": 2, "grid.rows": 2, "grid.cols": 2,
                                    "hot_cells": str(int(rng.integers(4)))})
    kinds = [s.device_kinds()[int(k)] for k in rng.integers(0, 2, size=2)]
    cells = [s.hot_cells[0]] + [c for c in range(4) if c != s.hot_cells[0]][:1]
    uavs = tuple(UavState(u, kinds[u], cells[u]) for u in range(2))
    offsets = np.sort(rng.uniform(0.0, 2e-3, size=n_requests))
    reqs = tuple(Request(k, int(rng.integers(2)), 0, float(t), 0) for k, t in enumerate(offsets))
    return SwarmState(s, net_profile("lenet"), 0, uavs, s.hot_cells, reqs)


def least_totals(state):
    """Least queued total over every formation and placement: (any plan, plans within the caps)."""
    ids, L = list(state.uav_ids), state.profile.n_layers
    least, least_legal = np.inf, np.inf
    for pos in all_formations(state, 10**6):
        scorer = QueuedScorer(state, pos)
        for combo in itertools.product(itertools.product(ids, repeat=L), repeat=len(state.requests)):
            routes = {r.request_id: c for r, c in zip(state.requests, combo)}
            total = scorer.total(routes)
            least = min(least, total)
            if total < least_legal and scorer.feasible(routes):
                least_legal = total
    return least, least_legal


@pytest.mark.parametrize("seed", range(12))
def test_bounds_are_below_the_queued_total_of_every_plan_on_small_slots(seed):
    rng = np.random.default_rng(seed)
    state = random_slot(rng, n_requests=2)
    least, least_legal = least_totals(state)
    n = len(state.requests)
    q = queue_bound(state, best_rate_bps(state))
    assert q <= least * (1 + 1e-9)  # the queue bound holds even for plans over the caps
    assert free_bound_s(state) * n <= least_legal * (1 + 1e-9)
    assert q >= bounds_s(state)["milp_bound_s"] * n * 0.5  # not a dummy zero


def test_chunk_optimum_is_the_least_order_of_two_simultaneous_heads():
    # two requests at t=0 whose one head is 1 s of compute then 1 s of radio, nothing after:
    # one of them waits 1 s on the compute and the other finishes at 2 s, so 2 + 3 = 5 s
    assert chunk_optimum([0.0, 0.0], [(1.0, 1.0, 0.0)]) == pytest.approx(5.0)
    # heads (1 s compute, 0.5 s radio) and (1.5 s radio): both the first 1.5 + 2.5, both the
    # second 1.5 + 3, one of each 1.5 (radio at once) + 2 (computed meanwhile, sent after)
    assert chunk_optimum([0.0, 0.0], [(1.0, 0.5, 0.0), (0.0, 1.5, 0.0)]) == pytest.approx(3.5)


def test_the_queue_bound_is_strictly_tighter_than_the_isolated_bound_on_a_crowded_capture_uav():
    rng = np.random.default_rng(0)
    state = random_slot(rng, 2)
    state = SwarmState(state.scenario, state.profile, 0, state.uavs, state.hot_cells,
                       (Request(0, 0, 0, 0.0, 0), Request(1, 0, 0, 1e-5, 0)))
    b = bounds_s(state)
    assert b["queue_bound_s"] > b["milp_bound_s"] * 1.05
    least, least_legal = least_totals(state)
    assert free_bound_s(state) * 2 <= least_legal * (1 + 1e-9)


def test_best_known_proves_slots_optimal_where_the_plan_meets_the_bound_and_only_there():
    s = resolve_scenario(overrides={"net": "lenet", "requests": 12, "slots": 3})
    seen = set()
    for state, plan, cost in run_planner(make_planner("best-known", s, search_moves=300), s):
        if not state.requests:
            continue
        info = plan.info
        seen.add(info["status"])
        assert info["bound_s"] == pytest.approx(max(info["milp_bound_s"], info["queue_bound_s"]), rel=1e-9)
        if info["status"] == "exact":
            assert info["proof"] == "bound met"
            assert cost.mean_s == pytest.approx(info["bound_s"], rel=1e-9)
        else:
            assert cost.mean_s > info["bound_s"] * (1 + 1e-9)
    assert "exact" in seen


def test_plan_gives_search_and_best_known_the_formation_rounds_it_is_told():
    import argparse

    from splitinfer.cli.plan_cmd import planner_kwargs

    args = argparse.Namespace(time_limit=60.0, milp_nodes=10, search_moves=5, formation_rounds=0,
                              policy=None, a2c_policy=None)
    kw = planner_kwargs(args)
    assert kw["search"]["formation_rounds"] == kw["best-known"]["formation_rounds"] == 0
    s = resolve_scenario(overrides={"net": "lenet"})
    assert make_planner("best-known", s, **kw["best-known"]).fallback.formation_rounds == 0


def test_the_large_unseen_swarms_are_the_held_out_ones():
    """Any-swarm training must not see these swarms: their flags are fixed."""
    from benchmarks.planners import SCENARIOS

    def flags(name):
        argv = SCENARIOS[name][0]
        return {argv[i]: argv[i + 1] for i in range(0, len(argv), 2)}

    held_out = {"unseen-lenet-30": {"--net": "lenet", "--uavs": "30", "--grid": "10x10", "--hot-cells": "4"},
                "unseen-lenet-50": {"--net": "lenet", "--uavs": "50", "--grid": "12x12", "--hot-cells": "6",
                                    "--devices": "rpi-512,rpi-256"},
                "unseen-alexnet-50": {"--net": "alexnet", "--uavs": "50", "--grid": "12x12", "--hot-cells": "5"}}
    for name, want in held_out.items():
        got = flags(name)
        assert {k: got[k] for k in want} == want
        assert "--devices" in want or "--devices" not in got
