"""A queueing-aware lower bound on a slot's queued total: the queues at each capture UAV.

Every request starts on the UAV ``s`` that captured it, and until its route first leaves ``s``
it uses only ``s``'s own compute and radio. So for each request the route chooses a *head*:
the first layer ``j`` not run on ``s`` (or none: the whole net on ``s``). The head is
``p`` = compute of layers 1..j-1 on ``s`` (cpu(s)), then ``t`` = sending layer j's input from
``s`` (tx(s)); after it, the request needs at least ``q`` = the least isolated latency of layers
j..L starting on another UAV. With every link at the best rate the grid allows, none of the
three depends on the formation, and a shorter stage never makes the best schedule later.

The FIFO schedule :func:`splitinfer.core.latency.simulate` computes is one schedule of these
heads on cpu(s) and tx(s) (other requests' stages on ``s`` only add delay), so for each source
the least sum over heads and over *every* order on its two resources of (finish + q - arrival)
is at most the sum of its requests' queued latencies. Requests of different sources share no
resource in this relaxation, and leaving requests out of a source's problem only lowers it, so
splitting a source's requests into chunks keeps the bound valid. Each chunk is solved exactly
by listing head choices and orders, within :data:`planner.solvers.budgets.QUEUE_SCHEDULES`
schedules per chunk (a count, never seconds); a source's requests are chunked in arrival order
where a chunk would exceed it. A lone request's chunk is its isolated optimum at the best rate.
"""
from __future__ import annotations

import itertools
import math
from typing import Sequence

from splitinfer.core.channel import transfer_s
from splitinfer.core.latency import compute_s
from splitinfer.core.plan import SwarmState

from planner.solvers.budgets import QUEUE_SCHEDULES

Head = tuple[float, float, float]  # (p on cpu(s), t on tx(s), q after leaving s)


def tails(state: SwarmState, rate_bps: float) -> list[dict[int, float]]:
    """tail[j][u]: least isolated seconds for layers j..L (1-based) with layer j on ``u``, its input there."""
    p, ids, e = state.profile, state.uav_ids, state.mults_per_s()
    L = p.n_layers
    out: list[dict[int, float]] = [{} for _ in range(L + 2)]
    out[L + 1] = {u: 0.0 for u in ids}
    for j in range(L, 0, -1):
        stay = {u: out[j + 1][u] for u in ids}
        if j < L:
            move = transfer_s(p.in_bytes(j + 1), rate_bps)
            best_two = sorted(ids, key=lambda v: out[j + 1][v])[:2]
            for u in ids:
                other = best_two[0] if best_two[0] != u or len(best_two) == 1 else best_two[1]
                if other != u:
                    stay[u] = min(stay[u], move + out[j + 1][other])
        out[j] = {u: compute_s(p.layers[j - 1].mults, e[u]) + stay[u] for u in ids}
    return out


def heads(state: SwarmState, source: int, rate_bps: float, tail: list[dict[int, float]] | None = None) -> list[Head]:
    """The non-dominated heads of a request captured by ``source`` (module docstring)."""
    p = state.profile
    L = p.n_layers
    tail = tail or tails(state, rate_bps)
    e = state.mults_per_s()[source]
    others = [u for u in state.uav_ids if u != source]
    options = [(compute_s(sum(layer.mults for layer in p.layers), e), 0.0, 0.0)]  # the whole net on s
    if others:
        for j in range(1, L + 1):
            local = compute_s(sum(layer.mults for layer in p.layers[: j - 1]), e) if j > 1 else 0.0
            options.append((local, transfer_s(p.in_bytes(j), rate_bps), min(tail[j][u] for u in others)))
    return [h for h in options if not any(o != h and all(a <= b for a, b in zip(o, h)) for o in options)]


def chunk_optimum(arrivals: Sequence[float], options: Sequence[Head]) -> float:
    """Least sum of (head finish + q - arrival) over head choices and orders on cpu(s) and tx(s)."""
    k = len(arrivals)
    best = float("inf")
    orders = list(itertools.permutations(range(k)))
    for choice in itertools.product(options, repeat=k):
        for on_cpu in orders:
            free, done_cpu = 0.0, [0.0] * k
            for r in on_cpu:
                p = choice[r][0]
                if p > 0.0:
                    free = max(free, arrivals[r]) + p
                    done_cpu[r] = free
                else:
                    done_cpu[r] = arrivals[r]
            for on_tx in orders:
                free, total = 0.0, 0.0
                for r in on_tx:
                    _, t, q = choice[r]
                    if t > 0.0:
                        free = max(free, done_cpu[r]) + t
                        total += free + q - arrivals[r]
                    else:
                        total += done_cpu[r] + q - arrivals[r]
                    if total >= best:
                        break
                else:
                    best = total
    return best


def schedules(k: int, n_options: int) -> int:
    """Schedules :func:`chunk_optimum` lists for ``k`` requests with ``n_options`` heads each."""
    return n_options**k * math.factorial(k) ** 2


def chunks(arrivals: Sequence[float], options: Sequence[Head], budget: int) -> list[list[int]]:
    """Indices of ``arrivals`` (sorted) cut in order into chunks of at most ``budget`` schedules
    each, and wherever a request arrives after every head before it could have finished."""
    longest = max(p + t for p, t, _ in options)
    out: list[list[int]] = []
    horizon = float("-inf")
    for i, a in enumerate(arrivals):
        if out and a < horizon and schedules(len(out[-1]) + 1, len(options)) <= budget:
            out[-1].append(i)
        else:
            out.append([i])
            horizon = a
        horizon = max(horizon, a) + longest
    return out


def queue_bound(state: SwarmState, rate_bps: float, budget: int = QUEUE_SCHEDULES) -> float:
    """Lower bound on the queued total (sum over requests) of every plan of ``state`` whose links
    are no faster than ``rate_bps`` (the best rate the grid allows bounds every formation)."""
    tail = tails(state, rate_bps)
    total = 0.0
    for source in sorted({r.source for r in state.requests}):
        options = heads(state, source, rate_bps, tail)
        arrivals = sorted(r.offset_s for r in state.requests if r.source == source)
        for idx in chunks(arrivals, options, budget):
            total += chunk_optimum([arrivals[i] for i in idx], options)
    return total
