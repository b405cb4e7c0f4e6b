"""The ``sim`` observation: each candidate UAV's cost as the cost model scores it, not as the
placement-order estimate reads it."""
from __future__ import annotations

import numpy as np

from splitinfer.core.config import resolve_scenario
from splitinfer.core.plan import SlotPlan, evaluate, in_fifo_order

from planner.evaluation.episodes import workload_slot
from planner.policy.views import SimView, sim_features


def _walk_to_last_layer(state):
    """A session of ``state`` with every decision but the last made (first allowed action)."""
    s = SimView.new_session(state)
    n = len(state.uavs) + len(state.requests) * state.profile.n_layers
    for _ in range(n - 1):
        s.step(int(np.flatnonzero(SimView.mask(s))[0]))
    return s


def test_sim_finish_and_delay_are_what_evaluate_scores():
    """At the slot's last decision the plan is complete for every candidate, so ``evaluate`` gives
    each one's exact cost: the feature's finish is the last request's queued latency from its
    input, and the delay is what the others' queued latencies grow by."""
    s0 = resolve_scenario(overrides={"net": "vgg16"})
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(6):
        state = workload_slot(s0, rng)
        if len(state.requests) < 2:
            continue
        s = _walk_to_last_layer(state)
        mask = SimView.mask(s)
        f = sim_features(s, mask).reshape(3, -1)
        last = in_fifo_order(state.requests)[-1]
        prefix = s.routes[last.request_id]
        others = [r.request_id for r in state.requests if r.request_id != last.request_id]
        totals = {}
        for slot, u in enumerate(s.ids):
            if not mask[slot]:
                assert (f[:, slot] == 0).all()
                continue
            routes = {**{k: tuple(v) for k, v in s.routes.items()}, last.request_id: tuple(prefix) + (u,)}
            cost = evaluate(state, SlotPlan(s.positions(), routes))
            totals[u] = (cost.requests[last.request_id].predicted_s, sum(cost.requests[k].predicted_s for k in others))
        # differences between candidates: independent of when the layer's input is ready
        us = sorted(totals)
        for u in us[1:]:
            a, b = s.slot_of[us[0]], s.slot_of[u]
            assert np.isclose((f[0, b] - f[0, a]) * s.scale, totals[u][0] - totals[us[0]][0], rtol=1e-4, atol=1e-6)
            assert np.isclose((f[2, b] - f[2, a]) * s.scale, totals[u][1] - totals[us[0]][1], rtol=1e-4, atol=1e-6)
        checked += 1
    assert checked >= 3


def test_sim_view_sees_the_source_radio_free_where_the_placement_order_estimate_does_not():
    """Two VGG16 requests from UAV 3 a second apart, the first run on UAV 3 but its last two layers
    sent to UAV 1: the placement-order estimate books that send (about a request later) on UAV 3's
    radio first, so the second request reads as waiting about a request on every UAV; the cost
    model serves the radio in order of readiness, so on UAV 0 it starts at once."""
    from splitinfer.core.costs import net_profile
    from splitinfer.core.plan import Request, SwarmState, UavState

    s0 = resolve_scenario(overrides={"net": "vgg16"})
    kinds = s0.device_kinds()
    cells = [0, 4, 12, 20, 24]
    state = SwarmState(s0, net_profile("vgg16"), 0, tuple(UavState(u, kinds[u], cells[u]) for u in range(5)),
                       (0, 24), (Request(0, 3, 0, 0.0, 0), Request(1, 3, 0, 1.0, 0)))
    s = SimView.new_session(state)
    for u in range(5):
        s.step(cells[u])
    for u in (3,) * 14 + (1, 1):
        assert SimView.mask(s)[u]
        s.step(u)
    mask = SimView.mask(s)
    old = s.uav_features(mask)[:, 5]  # finish of the layer there, placement-order estimate
    new = sim_features(s, mask).reshape(3, -1)[0]
    assert mask[0] and mask[3]
    assert old[0] > 0.5 and abs(old[0] - old[3]) < 0.1  # the estimate: UAV 0 no better than the busy source
    assert new[0] < 0.1 < 0.5 < new[3]  # the cost model: UAV 0 at once, UAV 3 after the first request
