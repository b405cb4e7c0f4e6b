"""Latency of a placement (paper eqs. 8-11), with the FIFO queues the runtime really has.

A request captured by UAV s with route (u_1 .. u_L) is a chain of stages:
  tx(s -> u_1) of K_0 if s != u_1          (eq. 9, t_s)
  for each run of consecutive layers on one UAV u: compute sum c_j / e_u on cpu(u)   (eq. 10)
  tx(u -> u') of K_j where the route changes UAV                                     (eq. 11)
Each UAV has one compute resource and one transmitting radio, each serving in FIFO order of
readiness, exactly as a worker runs (one compute thread, one paced sender). ``simulate``
is a small discrete-event pass over that; ``isolated_s`` is the paper's sum (no queueing).
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from splitinfer.core.channel import transfer_s
from splitinfer.core.costs import NetProfile

RateFn = Callable[[int, int], float]  # (tx uav, rx uav) -> bits per second


@dataclass(frozen=True)
class Stage:
    resource: tuple[str, int]  # ("cpu", uav) or ("tx", uav)
    duration_s: float
    layers: tuple[int, ...] = ()  # paper layers computed (cpu stages)
    n_bytes: int = 0  # bytes sent (tx stages)
    dest: int | None = None


@dataclass(frozen=True)
class Timed:
    """A request to time: when it was captured, by whom, and the UAV chosen for each layer."""

    request_id: int
    source: int
    arrival_s: float
    route: tuple[int, ...]


def compute_s(mults: float, mults_per_s: float) -> float:
    """Seconds a UAV doing ``mults_per_s`` (e_i) takes for ``mults`` multiplications: c_j / e_i (eq. 10)."""
    return mults / mults_per_s


def segments(route: Sequence[int]) -> list[tuple[int, tuple[int, ...]]]:
    """Runs of consecutive layers on one UAV: [(uav, (j, ...)), ...], j 1-based."""
    out: list[tuple[int, tuple[int, ...]]] = []
    for j, uav in enumerate(route, start=1):
        if out and out[-1][0] == uav:
            out[-1] = (uav, out[-1][1] + (j,))
        else:
            out.append((uav, (j,)))
    return out


def stages(profile: NetProfile, source: int, route: Sequence[int],
           mults_per_s: Mapping[int, float], rate_bps: RateFn) -> list[Stage]:
    """The stage chain of one request (see module docstring)."""
    chain: list[Stage] = []
    holder = source
    for uav, layers in segments(route):
        if uav != holder:
            n = profile.in_bytes(layers[0])
            chain.append(Stage(("tx", holder), transfer_s(n, rate_bps(holder, uav)), n_bytes=n, dest=uav))
        compute = compute_s(sum(profile.layers[j - 1].mults for j in layers), mults_per_s[uav])
        chain.append(Stage(("cpu", uav), compute, layers=layers))
        holder = uav
    return chain


def isolated_s(profile: NetProfile, source: int, route: Sequence[int],
               mults_per_s: Mapping[int, float], rate_bps: RateFn) -> float:
    """The request's latency on an idle swarm: the paper's t_s + sum c_j/e_i + sum K_j/rho."""
    return sum(s.duration_s for s in stages(profile, source, route, mults_per_s, rate_bps))


def shared_bytes(profile: NetProfile, source: int, route: Sequence[int]) -> int:
    """Bytes that cross the radio for one request (K_0 if offloaded, K_j at each UAV change)."""
    total, holder = 0, source
    for uav, layers in segments(route):
        if uav != holder:
            total += profile.in_bytes(layers[0])
        holder = uav
    return total


def simulate(profile: NetProfile, requests: Sequence[Timed], mults_per_s: Mapping[int, float],
             rate_bps: RateFn) -> dict[int, float]:
    """Finish time of every request when all share the swarm's FIFO compute and radio queues.

    Events are served in order of readiness (ties by request order), so each resource serves
    FIFO; returns request id -> completion time (same clock as ``arrival_s``).
    """
    chains = {r.request_id: stages(profile, r.source, r.route, mults_per_s, rate_bps) for r in requests}
    free_at: dict[tuple[str, int], float] = {}
    done: dict[int, float] = {}
    heap = [(r.arrival_s, n, r.request_id, 0) for n, r in enumerate(requests)]
    heapq.heapify(heap)
    while heap:
        ready, order, rid, k = heapq.heappop(heap)
        chain = chains[rid]
        if k == len(chain):
            done[rid] = ready
            continue
        stage = chain[k]
        start = max(ready, free_at.get(stage.resource, 0.0))
        free_at[stage.resource] = start + stage.duration_s
        heapq.heappush(heap, (start + stage.duration_s, order, rid, k + 1))
    return done


class QueueTracker:
    """The FIFO queues as a planner fills a slot one layer at a time.

    A list-scheduling estimate of :func:`simulate` (requests are served in the order they are
    placed), for planners that need the queues while they decide; a finished plan is still
    scored by :func:`simulate` through :func:`splitinfer.core.plan.evaluate`.
    """

    def __init__(self, profile: NetProfile, uavs: Sequence[int]) -> None:
        self.profile = profile
        self.cpu_free = {u: 0.0 for u in uavs}
        self.tx_free = {u: 0.0 for u in uavs}

    def arrival(self, holder: int, ready: float, u: int, j: int, rate_bps: RateFn) -> float:
        """When layer j's input, ready on ``holder`` at ``ready``, is on UAV ``u`` (eqs. 9, 11)."""
        if u == holder:
            return ready
        return max(ready, self.tx_free[holder]) + transfer_s(self.profile.in_bytes(j), rate_bps(holder, u))

    def starts(self, holder: int, ready: float, uavs: Sequence[int], link_s: np.ndarray) -> np.ndarray:
        """When each UAV of ``uavs`` could start a layer whose input is ready on ``holder`` at
        ``ready``, :meth:`finish`'s start for all of them at once: ``link_s`` is each one's
        transfer time from ``holder`` (its own entry is not read)."""
        arrive = max(ready, self.tx_free[holder]) + link_s
        arrive[np.asarray(uavs) == holder] = ready
        return np.maximum(arrive, np.fromiter((self.cpu_free[u] for u in uavs), float, len(uavs)))

    def finish(self, holder: int, ready: float, u: int, j: int, rate_bps: RateFn, mults_per_s: float) -> float:
        """When UAV ``u`` would finish layer j, behind what it already has queued (eq. 10)."""
        start = max(self.arrival(holder, ready, u, j, rate_bps), self.cpu_free[u])
        return start + compute_s(self.profile.layers[j - 1].mults, mults_per_s)

    def place(self, holder: int, ready: float, u: int, j: int, rate_bps: RateFn, mults_per_s: float) -> float:
        """Put layer j on ``u``: the radio and the compute queue it uses are busy until then."""
        arrive = self.arrival(holder, ready, u, j, rate_bps)
        if u != holder:
            self.tx_free[holder] = arrive
        self.cpu_free[u] = max(arrive, self.cpu_free[u]) + compute_s(self.profile.layers[j - 1].mults, mults_per_s)
        return self.cpu_free[u]
