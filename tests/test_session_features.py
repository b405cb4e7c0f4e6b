"""The per-UAV rows a learned policy reads while placing a layer, against the queues they describe:
each UAV's finish of the layer and of the request's rest, the queue ahead and the transfer from
the holder, as :class:`~splitinfer.core.latency.QueueTracker` books them, in units of one request's
compute on the fastest UAV."""
from __future__ import annotations

import numpy as np

from splitinfer.core.channel import transfer_s
from splitinfer.core.config import resolve_scenario
from splitinfer.core.latency import compute_s

from planner.policy import any_swarm
from planner.training.held_out import random_swarm_slots


def _expected(s, mask):
    req, j, holder, ready = s.holder_ready()
    q, look = s.queues, s.look
    rows = []
    for k, u in enumerate(s.ids):
        link = 0.0 if u == holder else transfer_s(s.profile.in_bytes(j), s.rates(holder, u))
        start = max(q.arrival(holder, ready, u, j, s.rates), q.cpu_free[u])
        assert np.isclose(start + compute_s(s.profile.layers[j - 1].mults, s.e[u]),
                          q.finish(holder, ready, u, j, s.rates, s.e[u]))
        rows.append([u == holder, look.cpu_left[u] / s.state.compute_cap(u),
                     look.mem_left[u] / s.state.kind(u).memory_bytes, j in look.resident[u], mask[k],
                     min((q.finish(holder, ready, u, j, s.rates, s.e[u]) - ready) / s.scale, 10.0),
                     min((start + compute_s(s.tail_mults[j - 1], s.e[u]) - ready) / s.scale, 10.0),
                     min(max(0.0, q.cpu_free[u] - ready) / s.scale, 10.0), min(link / s.scale, 10.0)])
    return np.array(rows, dtype=np.float32)


def test_uav_rows_are_the_queues_booked_so_far():
    base = resolve_scenario(overrides={"net": "alexnet", "uavs": 5})
    rng = np.random.default_rng(5)
    checked = busy = 0
    for state in random_swarm_slots(base, 8, seed=21):
        s = any_swarm.new_session(state)
        while not s.done:
            m = any_swarm.mask(s)
            if not s.positioning:
                m_n = m[:len(s.ids)]
                got = s.uav_features(m_n)
                assert np.allclose(got, _expected(s, m_n), rtol=1e-6, atol=1e-7), (state.scenario.uavs, s.current())
                busy += int((got[:, 7] > 0).any())  # some UAV already had work queued
                checked += 1
            s.step(int(rng.choice(np.flatnonzero(m))))
    assert checked >= 50 and busy >= 10
