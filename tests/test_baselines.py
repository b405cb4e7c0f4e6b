"""The greedy baseline times its candidates with the cost model's queues (served in order of
readiness), not with an estimate that books each radio in the order layers are placed."""
from dataclasses import replace

import numpy as np
import pytest

from splitinfer.core.config import resolve_scenario
from splitinfer.core.latency import Timed, simulate
from splitinfer.core.plan import in_fifo_order, rate_fn

from planner.evaluation.episodes import run_planner, sample_slot
from planner.planners.registry import make_planner
from planner.solvers.list_scheduling import ready_routes
from planner.solvers.resources import Ledger


def mean_latency(name, scenario, seeds):
    lat = []
    for seed in seeds:
        s = replace(scenario, seed=seed)
        lat += [r.predicted_s for _, _, cost in run_planner(make_planner(name, s), s) for r in cost.requests.values()]
    return float(np.mean(lat))


def test_repaired_greedy_beats_the_placement_order_estimate_on_vgg16():
    s = resolve_scenario(overrides={"net": "vgg16", "uavs": 5})
    placed, ready = mean_latency("greedy-placed", s, [0, 1]), mean_latency("greedy", s, [0, 1])
    assert ready < 0.95 * placed  # about 16 % lower here: the estimate kept requests on busy sources


@pytest.mark.parametrize("net", ["lenet", "alexnet"])
def test_each_greedy_choice_is_the_least_cost_under_simulate(net):
    """Replaying the choices: every layer went to a candidate whose added cost, timed by
    simulate over the requests placed so far, is the least among the candidates."""
    s = resolve_scenario(overrides={"net": net})
    state = sample_slot(s, np.random.default_rng(3))
    pos = state.positions()
    routes = ready_routes(state, pos)
    rates, e, ledger, placed = rate_fn(state, pos), state.mults_per_s(), Ledger(state), []
    for req in in_fifo_order(state.requests):
        prefix = ()
        for j, u in enumerate(routes[req.request_id], start=1):
            def cost(v):
                done = simulate(state.profile, [*placed, Timed(req.request_id, req.source, req.offset_s, prefix + (v,))],
                                e, rates)
                return sum(done.values())
            cands = ledger.candidates(j)
            assert u in cands
            assert cost(u) <= min(cost(v) for v in cands) * (1 + 1e-12)
            ledger.take(u, j)
            prefix += (u,)
        placed.append(Timed(req.request_id, req.source, req.offset_s, prefix))
