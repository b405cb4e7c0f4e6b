"""The training runs of the paper's MDP behind Figs 8, 14, 15 and 17, trained to a budget that
converges and shared between figures: one run per (net, reward, S_f, QoS shape, algorithm) in a
suite run, so Fig. 8's AlexNet agent is Fig. 14's at S_f = 1 and Fig. 17's PPO is Fig. 8's LeNet.

Each run trains unmasked, from scratch (the paper's setting), with
:class:`splitinfer.bench.training_runs.Run`, and is then checked over fresh random slots
(respect per step and per request, hot-cell coverage). The step from which its return is flat
(:func:`planner.training.plateau.plateau_step`) is read from its own reward curve, so every row
can say whether the budget was enough.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from planner.training.plateau import plateau_step
from splitinfer.bench.paper.common import Ctx, episodes_for, make_scenario

#: environment steps of one run in the full suite, per MDP. A pilot on AlexNet (5 UAVs, S_f = 1,
#: seed 0) found the paper's MDP return flat within its noise from its first steps (the +1 per
#: legal step is earned at random), and ours climbing for its first 30,000-75,000 steps and then
#: gaining a few per cent more by 300,000, within the noise of each 150,000-step stretch; each
#: run's own flat point is reported beside its numbers, so a row says whether its budget was enough.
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
    plateau: int | None  # first step from which the return is flat within its noise (planner.training.plateau)

    def first_last(self) -> tuple[float, float] | None:
        """Mean return over the first and the last tenth of the episodes (at least one each)."""
        r = [c[1] for c in self.run.curve]
        if not r:
            return None
        k = max(1, len(r) // 10)
        return sum(r[:k]) / k, sum(r[-k:]) / k

    def summary(self) -> dict:
        return {**self.check, "steps": self.steps, "seconds": self.seconds, "plateau": self.plateau,
                "first_last_return": self.first_last()}

    def trained(self) -> str:
        ends = self.first_last()
        moved = (f", mean return {ends[0]:.1f} over the first tenth of episodes and {ends[1]:.1f} over the last"
                 if ends else "")
        where = (f"return flat from step {self.plateau:,}" if self.plateau is not None
                 else "return still moving at the end")
        return f"{self.steps:,} steps, {self.seconds:.0f} s{moved}, {where}"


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
        ctx.runs[key] = PaperRun(run, run.check(episodes_for(ctx)), steps, seconds, plateau_step(run.curve))
    return ctx.runs[key]
