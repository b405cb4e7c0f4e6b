"""Earliest-finish list scheduling of a slot's layers: the routes the ``greedy`` planner serves and
every search starts from.

Requests are served one by one in arrival order, and each layer goes to the UAV that finishes it
soonest among those with memory and compute left for it. "Soonest" counts the transfer from the
UAV holding the activation and the time the candidate is already busy with earlier requests of
the slot: a list-scheduling estimate of the FIFO queues (requests taken in arrival order), built
from the same costs; a plan's predicted latency still comes from :func:`splitinfer.core.plan.evaluate`.
"""
from __future__ import annotations

from splitinfer.core.latency import QueueTracker
from splitinfer.core.plan import SwarmState, in_fifo_order, rate_fn

from planner.solvers.resources import Ledger


def greedy_routes(state: SwarmState, positions: dict[int, int]) -> dict[int, tuple[int, ...]]:
    """Earliest-finish list scheduling of every request, layer by layer, within resource caps."""
    rates = rate_fn(state, positions)
    e = state.mults_per_s()
    ledger = Ledger(state)
    queues = QueueTracker(state.profile, state.uav_ids)
    routes: dict[int, tuple[int, ...]] = {}
    for req in in_fifo_order(state.requests):
        holder, ready, route = req.source, req.offset_s, []
        for j in range(1, state.profile.n_layers + 1):
            u = min(ledger.candidates(j), key=lambda v: queues.finish(holder, ready, v, j, rates, e[v]))
            ready = queues.place(holder, ready, u, j, rates, e[u])
            ledger.take(u, j)
            route.append(u)
            holder = u
        routes[req.request_id] = tuple(route)
    return routes
