"""Queue-aware improvement of placements, scored by the runtime's own FIFO latency model.

The MILP in :mod:`planner.solvers.milp` is exact for the paper's isolated latency; the runtime's
latency also queues requests that share a UAV's compute or radio (:func:`splitinfer.core.latency.simulate`).
:func:`improve` is a first-improvement local search on that queued objective: move any contiguous
block of a request's layers (one layer, a tail, the whole request) to one UAV, keeping 8a-8b.
:func:`polish` applies it to a finished plan (positions kept) and says what it gained.

The search's budget is a count of *evaluated moves* (candidates scored on the queued objective),
never seconds, so a seeded plan is the same on any machine and under any load.
:data:`SEARCH_MOVES` is the one budget every planner that searches gets per search.
"""
from __future__ import annotations

import time
from typing import Mapping

from splitinfer.core.plan import SlotPlan, SwarmState

from planner.solvers.budgets import SEARCH_MOVES
from planner.solvers.scoring import QueuedScorer


def _moves(routes: dict[int, tuple[int, ...]], ids: list[int], L: int, frozen: Mapping[int, int] | None = None):
    """Move any contiguous block of a request's layers (i..k) to one UAV, longest blocks first;
    the first ``frozen[rid]`` layers of a request stay where they are.

    Blocks include single layers, tails and whole requests. Moving blocks rather than only
    single layers and tails lets the search leave minima where one layer alone cannot move
    without an extra hop (on VGG16 it lowered both ``static``'s and ``ppo``'s latency ~1.5 %).
    """
    for rid, route in routes.items():
        for i in range((frozen or {}).get(rid, 0), L):
            for k in range(L - 1, i - 1, -1):
                for u in ids:
                    if any(v != u for v in route[i:k + 1]):
                        yield rid, route[:i] + (u,) * (k - i + 1) + route[k + 1:]


def improve(scorer: QueuedScorer, routes: Mapping[int, tuple[int, ...]], moves: int = SEARCH_MOVES,
            max_passes: int = 20, frozen: Mapping[int, int] | None = None) -> tuple[dict[int, tuple[int, ...]], float]:
    """First-improvement local search on the queued total, at most ``moves`` evaluated moves.

    ``frozen`` (request id -> layer count): layers already decided that no move may change (the
    imitation expert completing a partly made plan, :mod:`planner.training.dagger`).

    A move is evaluated when it is scored (moves that would break a cap of a feasible start are
    skipped unscored). Keeps feasibility if it starts feasible. Deterministic: no clock involved.
    """
    best = dict(routes)
    best_total = scorer.total(best)
    keep_feasible = scorer.feasible(best)
    ids = list(scorer.state.uav_ids)
    L = scorer.state.profile.n_layers
    left = moves
    for _ in range(max_passes):
        improved = False
        for rid, route in _moves(best, ids, L, frozen):
            if left <= 0:
                return best, best_total
            cand = {**best, rid: route}
            if keep_feasible and not scorer.feasible(cand):
                continue
            total = scorer.total(cand)
            left -= 1
            if total < best_total - 1e-12:
                best, best_total, improved = cand, total, True
        if not improved:
            break
    return best, best_total


def polish(state: SwarmState, plan: SlotPlan, moves: int = SEARCH_MOVES) -> tuple[SlotPlan, dict]:
    """``plan`` improved by :func:`improve` at its own positions within ``moves`` evaluated moves.

    Never worse on the queued total, and only feasible moves from a feasible plan; a plan that
    already breaks a cap (unmasked policy) is returned unchanged rather than traded for another
    violation. ``info``: ``polish_s`` (time spent) and ``polish_gain`` (share of the total saved).
    """
    if not state.requests or moves <= 0:
        return plan, {"polish_s": 0.0, "polish_gain": 0.0}
    t0 = time.perf_counter()
    scorer = QueuedScorer(state, plan.positions)
    if not scorer.feasible(plan.routes):
        return plan, {"polish_s": time.perf_counter() - t0, "polish_gain": 0.0, "polish_skipped": "infeasible"}
    before = scorer.total(plan.routes)
    routes, after = improve(scorer, plan.routes, moves=moves)
    out = SlotPlan(dict(plan.positions), routes, info=dict(plan.info))
    return out, {"polish_s": time.perf_counter() - t0, "polish_gain": (before - after) / before if before > 0 else 0.0}
