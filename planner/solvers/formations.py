"""Legal formations for one slot: one UAV per cell (8g), every hot cell covered (8h), mobility limit.

Shared by every planner and the gym environment, so "which cells may UAV i take now" has one
answer. Coverage is checked as a bipartite matching of the UAVs still to place onto the hot cells
still uncovered, so a sequence of allowed choices always ends in a legal formation.
"""
from __future__ import annotations

from typing import Iterator, Mapping

import numpy as np

from splitinfer.core.plan import SwarmState


def reach_of(state: SwarmState):
    """``reach(uav, cell)``: can ``uav`` fly from its cell in ``state`` to ``cell`` within the
    mobility limit? Its grid and start cells are looked up once, for many questions."""
    limit, grid, start = state.scenario.mobility_cells, state.grid, state.positions()
    return lambda uav, cell: not limit or grid.moves(start[uav], cell) <= limit


def reachable(state: SwarmState, uav: int, cell: int) -> bool:
    return reach_of(state)(uav, cell)


def _can_cover(state: SwarmState, uavs: list[int], hot: list[int], reach=None) -> bool:
    """Can ``uavs`` (distinct) cover every cell of ``hot`` (free cells), respecting mobility?"""
    if len(hot) > len(uavs):
        return False
    if not state.scenario.mobility_cells:
        return True
    reach = reach or reach_of(state)
    match: dict[int, int] = {}  # hot cell -> uav

    def augment(u: int, seen: set[int]) -> bool:
        for h in hot:
            if h in seen or not reach(u, h):
                continue
            seen.add(h)
            if h not in match or augment(match[h], seen):
                match[h] = u
                return True
        return False

    covered = sum(augment(u, set()) for u in uavs)
    return covered >= len(hot)


def allowed_cells(state: SwarmState, placed: Mapping[int, int], uav: int) -> list[int]:
    """Cells UAV ``uav`` may take given the UAVs ``placed`` so far, so that a legal formation remains.

    A cell is allowed when the UAVs still to place can cover the hot cells left uncovered without
    it. Coverable sets stay coverable when a cell leaves them, so once the rest can cover every
    uncovered hot cell, every free reachable cell is allowed; otherwise only an uncovered hot cell
    can be, and only those are checked (at most the hot cells' count of matchings, not one a cell).
    """
    reach = reach_of(state)
    taken = set(placed.values())
    rest = [u for u in state.uav_ids if u not in placed and u != uav]
    uncovered = [h for h in state.hot_cells if h not in taken]
    free = [cell for cell in range(state.grid.n_cells) if cell not in taken]
    if state.scenario.mobility_cells:
        free = [cell for cell in free if reach(uav, cell)]
    if _can_cover(state, rest, uncovered, reach):
        return free
    return [cell for cell in free
            if cell in uncovered and _can_cover(state, rest, [h for h in uncovered if h != cell], reach)]


def legal(state: SwarmState, positions: Mapping[int, int]) -> bool:
    cells = list(positions.values())
    reach = reach_of(state)
    return (set(positions) == set(state.uav_ids) and len(set(cells)) == len(cells)
            and all(state.grid.contains(c) for c in cells)
            and all(h in set(cells) for h in state.hot_cells)
            and all(reach(u, c) for u, c in positions.items()))


def random_formation(state: SwarmState, rng: np.random.Generator) -> dict[int, int]:
    """A uniformly random legal choice, UAV by UAV (in random order)."""
    placed: dict[int, int] = {}
    for uav in rng.permutation(list(state.uav_ids)):
        cells = allowed_cells(state, placed, int(uav))
        placed[int(uav)] = int(rng.choice(cells)) if cells else state.positions()[int(uav)]
    return {u: placed[u] for u in state.uav_ids}


def neighbours(state: SwarmState, positions: Mapping[int, int]) -> Iterator[dict[int, int]]:
    """Legal formations one change away: a UAV moved to a free cell, or two UAVs swapped."""
    ids = list(state.uav_ids)
    taken = set(positions.values())
    for u in ids:
        for cell in range(state.grid.n_cells):
            if cell not in taken:
                cand = {**positions, u: cell}
                if legal(state, cand):
                    yield cand
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            u, v = ids[a], ids[b]
            cand = {**positions, u: positions[v], v: positions[u]}
            if legal(state, cand):
                yield cand


def all_formations(state: SwarmState, limit: int) -> list[dict[int, int]] | None:
    """Every legal formation, or None if there are more than ``limit``."""
    ids = list(state.uav_ids)
    out: list[dict[int, int]] = []

    def rec(k: int, placed: dict[int, int]) -> bool:
        if k == len(ids):
            out.append(dict(placed))
            return len(out) <= limit
        for cell in allowed_cells(state, placed, ids[k]):
            placed[ids[k]] = cell
            if not rec(k + 1, placed):
                return False
            del placed[ids[k]]
        return True

    return out if rec(0, {}) else None


def compact_formation(state: SwarmState) -> dict[int, int]:
    """Hot cells covered by the UAVs nearest them, the rest packed around the hot cells' centroid.

    The starting point of formation searches: with the paper's plain SNR, rates only fall with
    distance, so a tight cluster around the hot cells is the natural first guess. Falls back to
    the current positions when the mobility limit forbids it.
    """
    grid = state.grid
    hot = list(state.hot_cells)
    if hot:
        cy = np.mean([grid.center_m(h)[1] for h in hot])
        cx = np.mean([grid.center_m(h)[0] for h in hot])
    else:
        cx, cy = grid.cols * grid.cell_m / 2, grid.rows * grid.cell_m / 2
    order = sorted(range(grid.n_cells), key=lambda c: (c not in hot, np.hypot(grid.center_m(c)[0] - cx,
                                                                          grid.center_m(c)[1] - cy), c))
    cells = order[: len(state.uavs)]
    # fastest UAVs in the most central cells
    by_speed = sorted(state.uav_ids, key=lambda u: -state.kind(u).mults_per_s)
    central = sorted(cells, key=lambda c: (np.hypot(grid.center_m(c)[0] - cx, grid.center_m(c)[1] - cy), c))
    cand = dict(zip(by_speed, central))
    cand = {u: cand[u] for u in state.uav_ids}
    return cand if legal(state, cand) else state.positions()
