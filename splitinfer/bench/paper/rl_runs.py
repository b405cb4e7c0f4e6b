"""The training runs of the paper's MDP behind Figs 8, 14, 15 and 17, trained to a budget that
converges and shared between figures: one run per (net, reward, S_f, QoS shape, algorithm) in a
suite run, so Fig. 8's AlexNet agent is Fig. 14's at S_f = 1 and Fig. 17's PPO is Fig. 8's LeNet.

Each run trains unmasked, from scratch (the paper's setting), with
:class:`splitinfer.bench.training_runs.Run`, and is then checked over fresh random slots
(respect per step and per request, hot-cell coverage). Its plateau (:func:`plateau`) is read
from its own reward curve, so every row can say whether the budget was enough.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from splitinfer.bench.paper.common import Ctx, episodes_for, make_scenario

#: environment steps of one run in the full suite, per MDP. A pilot on AlexNet (5 UAVs, S_f = 1,
#: seed 0) found the paper's MDP flat from 25,000 steps on (return and respect), and ours still
#: rising at 75,000 and slowing by 100,000; each run's own plateau (:func:`plateau`) is reported
#: beside its numbers, so a row says whether its budget was enough.
CONVERGED_STEPS = {"paper": 60_000, "ours": 150_000, "request": 60_000}
#: the same runs under ``--quick`` (tests): a few rollouts, to exercise the code only
QUICK_STEPS = 768

#: the MDPs the figures train, each as (constraint reward, state with the layer-taken bit), and
#: the label a figure gives it. "ours" is the smallest change we found that learns from scratch:
#: per legal request (``reward="request"``), the formation and all L x N steps of a request must come
#: out legal before anything is paid, which a policy starting at random never sees; per legal
#: layer it is paid often enough, once the state says whether the layer is already taken.
VARIANTS = {"paper": ("paper", False), "ours": ("layer", True), "request": ("request", True)}
LABELS = {"paper": "paper's MDP (+1 per legal step)",
          "ours": "ours: +N per legal layer, layer-taken bit in the state",
          "request": "+L x N per legal request, layer-taken bit in the state"}
#: the label's short form, for legends
SHORT = {"paper": "paper's reward", "ours": "ours", "request": "per legal request"}
#: the MDPs every paper-MDP figure shows, the paper's first ("request" only in fig08-reward)
SHOWN = ("paper", "ours")


@dataclass
class PaperRun:
    run: object  # splitinfer.bench.training_runs.Run
    check: dict  # Run.check over fresh slots: respect_requests, respect_steps, hot_coverage
    steps: int
    seconds: float  # wall time of the training
    plateau: int | None  # first step after which the smoothed return stays near its final level

    def summary(self) -> dict:
        return {**self.check, "steps": self.steps, "seconds": self.seconds, "plateau": self.plateau}

    def trained(self) -> str:
        where = f"plateau at {self.plateau:,}" if self.plateau is not None else "no plateau found"
        return f"{self.steps:,} steps, {self.seconds:.0f} s, {where}"


def run_steps(ctx: Ctx, variant: str) -> int:
    return QUICK_STEPS if ctx.quick else CONVERGED_STEPS[variant]


def paper_run(ctx: Ctx, net: str, variant: str = "paper", s_f: float = 1.0, qos: str = "paper",
              algo: str = "ppo") -> PaperRun:
    """The unmasked agent trained on the paper's MDP (``variant``: :data:`VARIANTS`) for ``net``
    (5 UAVs), once per suite run."""
    from splitinfer.bench.training_runs import Run

    key = (net, variant, float(s_f), qos, algo)
    if key not in ctx.runs:
        steps = run_steps(ctx, variant)
        reward, taken = VARIANTS[variant]
        ctx.say(f"training unmasked {algo} on {LABELS[variant]}, {net}, QoS {qos}, S_f = {s_f:g}, {steps} steps")
        t0 = time.perf_counter()
        run = Run(make_scenario(net=net, uavs=5, seed=ctx.seed), algo=algo, masked=False, env="paper", seed=ctx.seed,
                  s_f=s_f, qos=qos, reward=reward, observe_taken=taken).learn(steps)
        seconds = time.perf_counter() - t0
        ctx.runs[key] = PaperRun(run, run.check(episodes_for(ctx)), steps, seconds, plateau(run.curve))
    return ctx.runs[key]


def plateau(curve: list[tuple[int, float, int]], band: float = 0.05) -> int | None:
    """The first timestep after which the trailing mean return (a tenth of the episodes, at least
    10) stays within ``band`` of the smoothed curve's range (or 2 % of its final level, the larger)
    of its final value; None with fewer than 20 episodes."""
    if len(curve) < 20:
        return None
    r = np.array([c[1] for c in curve], float)
    w = max(10, len(r) // 10)
    means = np.convolve(r, np.ones(w) / w, mode="valid")
    tol = max(band * (means.max() - means.min()), 0.02 * abs(means[-1]), 1e-9)
    outside = np.flatnonzero(np.abs(means - means[-1]) > tol)
    k = 0 if outside.size == 0 else int(outside[-1]) + 1
    return int(curve[k + w - 1][0])
