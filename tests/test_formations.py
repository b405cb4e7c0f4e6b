"""Which cells a UAV may take: every one from which a legal formation can still be finished,
checked against enumerating every way to place the UAVs left."""
from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from splitinfer.core.config import resolve_scenario
from splitinfer.core.costs import net_profile
from splitinfer.core.plan import SwarmState, UavState

from planner.solvers.formations import allowed_cells, legal


def _finishable(state, placed, uav, cell) -> bool:
    """By enumeration: some placement of the UAVs left, after ``uav`` takes ``cell``, is legal."""
    now = {**placed, uav: cell}
    if cell in placed.values():
        return False
    rest = [u for u in state.uav_ids if u not in now]
    free = [c for c in range(state.grid.n_cells) if c not in now.values()]
    return any(legal(state, {**now, **dict(zip(rest, cells))}) for cells in itertools.permutations(free, len(rest)))


def test_allowed_cells_are_exactly_those_a_legal_formation_can_be_finished_from():
    """Small swarms on small grids with a mobility limit, where covering the hot cells forbids
    cells: the allowed list is what enumeration says, forbidden cells included."""
    base = resolve_scenario(overrides={"net": "lenet", "uavs": 4})
    rng = np.random.default_rng(11)
    kinds = base.device_kinds()
    forbidden = checked = 0
    for _ in range(40):
        rows, cols = int(rng.integers(2, 4)), int(rng.integers(3, 4))
        n = rows * cols
        uavs = int(rng.integers(2, 5))
        s = dataclasses.replace(base, uavs=uavs, mobility_cells=int(rng.integers(1, 3)),
                                grid=dataclasses.replace(base.grid, rows=rows, cols=cols))
        start = rng.choice(n, uavs, replace=False)
        hot = tuple(int(h) for h in rng.choice(n, int(rng.integers(1, uavs + 1)), replace=False))
        state = SwarmState(s, net_profile("lenet"), 0,
                           tuple(UavState(u, kinds[u % len(kinds)], int(start[u])) for u in range(uavs)), hot, ())
        order = list(rng.permutation(uavs))
        placed: dict[int, int] = {}
        for u in map(int, order):
            got = allowed_cells(state, placed, u)
            want = [c for c in range(n) if _finishable(state, placed, u, c)]
            if not want:
                break  # no legal formation from here: nothing to compare
            assert got == want, (state.positions(), hot, placed, u)
            reach = [c for c in range(n) if c not in placed.values() and s.grid.grid().moves(int(start[u]), c) <= s.mobility_cells]
            forbidden += len(reach) - len(got)
            checked += 1
            placed[u] = int(rng.choice(got))
    assert checked >= 40 and forbidden >= 10  # the hot cells did forbid reachable free cells
