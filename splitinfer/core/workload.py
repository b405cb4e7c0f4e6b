"""The seeded workload: hot cells, starting positions and the request arrival schedule.

Kept apart from the system under test, so every planner and backend can be run on the same
workload. Arrivals are a Poisson process per UAV conditioned on the total count: given N
arrivals over the horizon, arrival times are i.i.d. uniform and sources uniform over UAVs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splitinfer.core.config import Scenario
from splitinfer.core.plan import Request


@dataclass(frozen=True)
class Workload:
    hot_cells: tuple[int, ...]
    start_cells: dict[int, int]  # uav id -> cell at slot 0
    requests: tuple[Request, ...]  # sorted by (slot, offset)

    def slot_requests(self, slot: int) -> tuple[Request, ...]:
        return tuple(r for r in self.requests if r.slot == slot)


def make_workload(scenario: Scenario, n_images: int) -> Workload:
    rng = np.random.default_rng(scenario.seed)
    n_cells = scenario.grid.rows * scenario.grid.cols
    hot = scenario.hot_cells or tuple(
        int(c) for c in sorted(rng.choice(n_cells, size=scenario.n_hot_cells, replace=False))
    )
    # Start on the hot cells first (8h holds from slot 0), the rest on distinct random cells.
    others = [int(c) for c in rng.permutation(n_cells) if c not in hot]
    cells = list(hot) + others[: scenario.uavs - len(hot)]
    start = {uav: cells[uav] for uav in range(scenario.uavs)}
    horizon = scenario.slots * scenario.slot_s
    times = np.sort(rng.uniform(0.0, horizon, size=scenario.requests))
    sources = rng.integers(0, scenario.uavs, size=scenario.requests)
    images = rng.integers(0, max(n_images, 1), size=scenario.requests)
    requests = []
    for rid, (t, src, img) in enumerate(zip(times, sources, images)):
        slot = min(int(t // scenario.slot_s), scenario.slots - 1)
        requests.append(Request(rid, int(src), slot, float(t - slot * scenario.slot_s), int(img)))
    return Workload(tuple(hot), start, tuple(requests))
