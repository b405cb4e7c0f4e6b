"""Figs 14 and 15: hot-cell coverage (the paper's QoS) against S_f, from agents trained on the paper's MDP."""
from __future__ import annotations

from splitinfer.bench.figures import _plt
from splitinfer.bench.paper.common import Ctx, Figure, _csv, _save, _scenario
from splitinfer.bench.paper.training_figs import _episodes, _respect_over_slots, _steps


def fig14(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run

    values = [0.0, 1.0] if ctx.quick else [0.0, 0.5, 1.0, 2.0]
    steps = _steps(ctx, 20_000)
    episodes = _episodes(ctx)
    sc = _scenario(net="alexnet", uavs=5, seed=ctx.seed)
    cov = {}
    for sf in values:
        ctx.say(f"training unmasked PPO on the paper's MDP with S_f = {sf}")
        cov[sf] = Run(sc, masked=False, env="paper", seed=ctx.seed, s_f=sf).learn(steps).check(episodes)["hot_coverage"]
    masked = _respect_over_slots("ppo-raw", sc, episodes, ctx.seed)["hot_coverage"]
    f1 = _csv(ctx, "fig14_qos.csv", ["s_f", "hot_coverage_unmasked"], [[k, v] for k, v in cov.items()])
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(values, [cov[v] for v in values], "-o", label="unmasked PPO, paper MDP")
    ax.axhline(masked, color="tab:green", ls="--", label="masked (coverage is a mask)")
    ax.set_xlabel("QoS coefficient S_f")
    ax.set_ylabel("slots with every hot cell covered")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8)
    png = _save(fig, ctx, "fig14.png", f"AlexNet, 5 UAVs, {steps} steps per S_f, {episodes} fresh slots")
    return [Figure("fig14", "Hot-cell coverage (QoS) vs S_f", "about 0.56 at S_f = 0, all hot cells at S_f = 1",
                   ", ".join(f"S_f={k:g}: {v:.2f}" for k, v in cov.items()) + f"; masked agent {masked:.2f}",
                   _coverage_agrees(cov, values), "training (PPO, paper MDP)", [png, f1],
                   "unmasked coverage is what each trained agent reached in this many steps; with masks "
                   "coverage is a constraint and always holds",
                   data={"coverage": {str(k): v for k, v in cov.items()}, "masked": masked})]


def _coverage_agrees(cov: dict, values: list) -> str:
    """Paper: about 0.56 at S_f = 0 and full coverage at S_f = 1."""
    at1 = max(v for k, v in cov.items() if k >= 1.0)
    if at1 >= 0.9 and at1 > cov[values[0]]:
        return "yes"
    return "partly" if at1 > cov[values[0]] + 0.1 else "no"
