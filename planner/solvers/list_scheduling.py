"""Earliest-finish list scheduling of a slot's layers: the routes the ``greedy`` planners serve and
every search starts from.

Requests are served one by one in arrival order, and each layer goes to the UAV that finishes it
soonest among those with memory and compute left for it. "Soonest" counts the transfer from the
UAV holding the activation and the time the candidate is already busy with earlier requests of
the slot. Two ways of counting the queues:

- :func:`ready_routes` (the ``greedy`` planner): every candidate is timed by
  :func:`splitinfer.core.latency.simulate` over the requests placed so far, the cost model itself,
  which serves each UAV's compute and radio in order of *readiness*; the key is when the layer
  would finish plus the delay the placement adds to the requests already placed (a layer ready
  early may overtake their stages, so it can push them back).
- :func:`greedy_routes` (``greedy-placed``, and the searches' warm start):
  :class:`splitinfer.core.latency.QueueTracker`, an estimate that books each UAV's radio and
  compute in the order layers are *placed*. A transfer booked at the end of one request then
  reads as blocking the radio for every later request of the same source, though the cost model
  serves those first when they are ready first, so moving a request off a busy source looks
  useless. A plan's predicted latency still comes from :func:`splitinfer.core.plan.evaluate`.
"""
from __future__ import annotations

from splitinfer.core.latency import QueueTracker, Timed, simulate
from splitinfer.core.plan import SwarmState, in_fifo_order, rate_fn

from planner.solvers.resources import Ledger


def greedy_routes(state: SwarmState, positions: dict[int, int]) -> dict[int, tuple[int, ...]]:
    """Earliest-finish list scheduling of every request, layer by layer, within resource caps,
    with the queues booked in placement order (:class:`~splitinfer.core.latency.QueueTracker`)."""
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


def ready_routes(state: SwarmState, positions: dict[int, int]) -> dict[int, tuple[int, ...]]:
    """Earliest-finish list scheduling of every request, layer by layer, within resource caps,
    each candidate timed by the cost model's own queues (served in order of readiness)."""
    rates = rate_fn(state, positions)
    e = state.mults_per_s()
    ledger = Ledger(state)
    profile = state.profile
    placed: list[Timed] = []
    routes: dict[int, tuple[int, ...]] = {}
    for req in in_fifo_order(state.requests):
        route: tuple[int, ...] = ()
        before = sum(simulate(profile, placed, e, rates).values()) if placed else 0.0

        def cost(v: int) -> float:
            done = simulate(profile, [*placed, Timed(req.request_id, req.source, req.offset_s, route + (v,))], e, rates)
            finish = done.pop(req.request_id)
            return finish + sum(done.values()) - before

        for j in range(1, profile.n_layers + 1):
            u = min(ledger.candidates(j), key=cost)
            ledger.take(u, j)
            route += (u,)
        placed.append(Timed(req.request_id, req.source, req.offset_s, route))
        routes[req.request_id] = route
    return routes
