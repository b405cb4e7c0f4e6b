"""A hill climb over legal formations (move one UAV, swap two), each scored by greedy placement."""
from __future__ import annotations

from splitinfer.core.plan import SwarmState

from planner.solvers.formations import compact_formation, legal, neighbours
from planner.solvers.list_scheduling import greedy_routes
from planner.solvers.scoring import QueuedScorer


def climb_formations(state: SwarmState, rounds: int = 3, keep: int = 2,
                     starts=None) -> list[tuple[float, dict[int, int]]]:
    """The ``keep`` best formations a ``rounds``-round hill climb visits, scored by greedy placement.

    Starts from ``starts`` (default: the current positions and
    :func:`~planner.solvers.formations.compact_formation`); each round scores every legal neighbour
    of the best so far. ``(queued total, positions)`` pairs, best first; ``rounds=0`` scores only the starts.
    """
    def score(pos):
        return QueuedScorer(state, pos).total(greedy_routes(state, pos))

    seen: dict[tuple, float] = {}
    best: list[tuple[float, dict[int, int]]] = []
    for pos in starts or (state.positions(), compact_formation(state)):
        key = tuple(sorted(pos.items()))
        if legal(state, pos) and key not in seen:
            seen[key] = score(pos)
            best.append((seen[key], pos))
    best.sort(key=lambda t: t[0])
    for _ in range(rounds):
        cur_total, cur = best[0]
        improved = False
        for cand in neighbours(state, cur):
            key = tuple(sorted(cand.items()))
            if key in seen:
                continue
            seen[key] = score(cand)
            best.append((seen[key], cand))
            improved |= seen[key] < cur_total - 1e-12
        best.sort(key=lambda t: t[0])
        if not improved:
            break
    return best[:keep] or [(float("inf"), state.positions())]
