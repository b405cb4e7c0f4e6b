"""Held-out slots that decide which checkpoint a training run keeps, and a policy's score on them.

Each kind draws from its own seed stream, never the expert's, PPO's, nor the seeds the tables
and tests report:

- :func:`random_slots`: random slots of one scenario (the per-scenario trainers);
- :func:`random_swarm_slots`: slots of random swarms within the any-swarm range (its trainer);
- :func:`workload_slots`: slots as ``splitinfer plan`` plays them, from workload seeds 5000 up;
- :func:`test_slots`: slots as ``splitinfer plan`` plays them, from workload seeds 3000-3999, which
  no trainer draws nor selects by: the learning curve and the paired comparisons of a policy with
  its starting point are measured on them.
"""
from __future__ import annotations

import numpy as np

from planner.evaluation.episodes import sample_slot, workload_slot
from planner.policy import any_swarm
from planner.policy.serving import served_total


def random_slots(scenario, n: int, seed: int, roster: tuple[int, int] | None = None) -> list:
    """``n`` random slots of ``scenario`` (``roster``: UAV counts drawn as the training draws them)."""
    rng = np.random.default_rng([seed, 31])
    return [sample_slot(scenario, rng, roster=roster) for _ in range(n)]


def random_swarm_slots(base, n: int, seed: int = 777, min_uavs: int = any_swarm.COVER["uavs"][0]) -> list:
    """``n`` slots, each of a random swarm for ``base``'s net of ``min_uavs`` UAVs or more
    (:func:`planner.policy.any_swarm.sample_scenario`)."""
    rng = np.random.default_rng([seed, 31])
    return [sample_slot(any_swarm.sample_scenario(base, rng, min_uavs), rng) for _ in range(n)]


def workload_slots(scenario, n: int, seed: int) -> list:
    """``n`` slots as ``splitinfer plan`` plays them, the k-th from workload seed 5000 + k."""
    rng = np.random.default_rng([seed, 31])
    return [workload_slot(scenario, rng, seeds=(5000 + k, 5001 + k)) for k in range(n)]


def test_slots(scenario, n: int, seed: int = 0) -> list:
    """``n`` (at most 1000) slots as ``splitinfer plan`` plays them, the k-th from workload seed 3000 + k."""
    rng = np.random.default_rng([seed, 97])
    return [workload_slot(scenario, rng, seeds=(3000 + k, 3001 + k)) for k in range(min(n, 1000))]


def mean_total(policy, slots) -> float:
    """Mean total queued latency of ``policy``'s own plans of ``slots``."""
    return float(np.mean([served_total(policy, st) for st in slots]))


def paired_change(policy, start, slots) -> dict:
    """Per slot, ``policy``'s total over ``start``'s own (no search), minus one: its mean and 95 %
    interval (normal, over the slots) and how many slots; below zero, ``policy`` plans faster."""
    d = np.array([served_total(policy, st) / served_total(start, st) - 1.0 for st in slots])
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("inf")
    return {"slots": len(d), "mean_change": float(d.mean()), "ci95": [float(d.mean() - half), float(d.mean() + half)]}


def mean_ratio(policy, slots, reference: list[float]) -> float:
    """Mean of (policy total / reference total) over ``slots``."""
    return float(np.mean([served_total(policy, st) / ref for st, ref in zip(slots, reference)]))
