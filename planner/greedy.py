"""``greedy``: the paper's heuristic baseline.

Paths are static (every UAV stays in its cell, so hot cells stay covered), requests are served
one by one in arrival order, and each layer goes to the UAV that finishes it soonest among those
with memory and compute left for it. "Soonest" counts the transfer from the UAV holding the
activation and the time the candidate is already busy with earlier requests of the slot: a
list-scheduling estimate of the FIFO queues (requests taken in arrival order), built from the
same costs; the plan's predicted latency still comes from :func:`splitinfer.plan.evaluate`.
"""
from __future__ import annotations

from splitinfer.channel import transfer_s
from splitinfer.plan import SlotPlan, SwarmState, rate_fn

from planner.base import Planner
from planner.resources import Ledger


class GreedyPlanner(Planner):
    name = "greedy"

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = state.positions()
        return SlotPlan(positions, greedy_routes(state, positions))


def greedy_routes(state: SwarmState, positions: dict[int, int]) -> dict[int, tuple[int, ...]]:
    """Earliest-finish list scheduling of every request, layer by layer, within resource caps."""
    rates = rate_fn(state, positions)
    e = state.mults_per_s()
    profile = state.profile
    ledger = Ledger(state)
    cpu_free = {u: 0.0 for u in state.uav_ids}
    tx_free = {u: 0.0 for u in state.uav_ids}
    routes: dict[int, tuple[int, ...]] = {}
    for req in sorted(state.requests, key=lambda r: (r.offset_s, r.request_id)):
        holder, ready, route = req.source, req.offset_s, []
        for j, layer in enumerate(profile.layers, start=1):
            best = None
            for u in ledger.candidates(j, profile.n_layers - j):
                if u == holder:
                    arrive, tx_end = ready, None
                else:
                    tx_start = max(ready, tx_free[holder])
                    arrive = tx_end = tx_start + transfer_s(profile.in_bytes(j), rates(holder, u))
                finish = max(arrive, cpu_free[u]) + layer.mults / e[u]
                if best is None or finish < best[0]:
                    best = (finish, u, tx_end)
            finish, u, tx_end = best
            if tx_end is not None:
                tx_free[holder] = tx_end
            cpu_free[u] = finish
            ledger.take(u, j)
            route.append(u)
            holder, ready = u, finish
        routes[req.request_id] = tuple(route)
    return routes
