"""Dummy policies and the served-latency helper the learned-planner tests share (test_planner, test_agnostic)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from planner.evaluation.episodes import run_planner
from planner.planners.registry import make_planner


class FirstAllowed:
    """Dummy policy: always the first action the masks allow."""

    def act(self, obs, mask):
        return int(np.flatnonzero(mask)[0])


class MaskedRandom:
    """Dummy policy: a uniformly random allowed action."""

    def __init__(self, seed=5):
        self.rng = np.random.default_rng(seed)

    def act(self, obs, mask):
        return int(self.rng.choice(np.flatnonzero(mask)))


def served_mean(s, seeds, policy=None, name="ppo-raw") -> float:
    """Mean queued latency per request of planner ``name`` over the seeded runs of ``s``; with
    ``policy``, the same planner (same observation and masks) with ``policy`` choosing instead."""
    lat = []
    for seed in seeds:
        ss = replace(s, seed=seed)
        planner = make_planner(name, ss)
        if policy is not None:
            policy.view = planner.policy.view
            planner.policy = policy
        for _, _, cost in run_planner(planner, ss):
            lat += [r.predicted_s for r in cost.requests.values()]
    return float(np.mean(lat))
