"""Figs 4-7, 18 and 19 from short training runs of the per-layer env (:mod:`splitinfer.bench.training_runs`)."""
from __future__ import annotations

import dataclasses

import numpy as np

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario, steps_for


def fig04_07(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run, smooth, trend

    nets = ["lenet", "alexnet", "vgg16"]
    steps = steps_for(ctx, 20_000)
    runs, rows = {}, []
    for net in nets:
        ctx.say(f"training masked PPO on {net} for {steps} steps (reward convergence)")
        runs[net] = Run(make_scenario(net=net, uavs=5, seed=ctx.seed), seed=ctx.seed).learn(steps)
        rows += [[net, t, r, l] for t, r, l in runs[net].curve]
    f1 = figure_csv(ctx, "fig04_07_rewards.csv", ["net", "timestep", "episode_return", "episode_length"], rows)
    plt = pyplot_module()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    out = {}
    for ax, net in zip(axes, nets):
        t, m = smooth(runs[net].curve)
        ax.plot(t, m)
        ax.set_title(net, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        out[net] = trend(runs[net].curve)
    axes[0].set_ylabel("episode return (= - latency / one request's compute)")
    png = save_figure(fig, ctx, "fig04_06.png", f"masked PPO on splitinfer/Layer-v0, Table 2 hyperparameters, {steps} steps, "
                                          "no imitation warm start")
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for net in nets:
        t, m = smooth(runs[net].curve)
        ax.plot(t, -m, label=net)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("latency penalty per episode")
    ax.legend(fontsize=8)
    png7 = save_figure(fig, ctx, "fig07.png", "the per-layer env's reward is minus the queued latency, so penalty = -return")
    rose = {n: (b is not None and a is not None and b > a) for n, (a, b) in out.items()}
    eps = {n: len(runs[n].curve) for n in nets}
    ours = "; ".join(f"{n}: mean return {a:.2f} -> {b:.2f} over {eps[n]} episodes" for n, (a, b) in out.items()
                     if a is not None)
    return [Figure("fig04-06", "Reward convergence per net", "returns rise and converge; VGG16 needs fewer episodes",
                   ours, "yes" if all(rose.values()) else "partly", "training (MaskablePPO)", [png, f1],
                   "VGG16 episodes are longer (16 layers), so it also sees fewer episodes per step",
                   {"trend": out, "episodes": eps}),
            Figure("fig07", "Latency penalty convergence", "penalties fall and converge",
                   "; ".join(f"{n}: penalty {-a:.2f} -> {-b:.2f}" for n, (a, b) in out.items() if a is not None),
                   "yes" if all(rose.values()) else "partly", "training (MaskablePPO)", [png7, f1])]


def fig18(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run, smooth, trend

    sizes = [3, 5] if ctx.quick else [3, 4, 5, 6]
    steps = steps_for(ctx, 20_000)
    rows, out = [], {}
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for n in sizes:
        run = Run(make_scenario(net="lenet", uavs=n, seed=ctx.seed, n_hot_cells=min(2, n)), seed=ctx.seed).learn(steps)
        rows += [[n, t, r] for t, r, _ in run.curve]
        t, m = smooth(run.curve)
        ax.plot(t, m, label=f"{n} UAVs")
        out[n] = trend(run.curve)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.legend(fontsize=8)
    f1 = figure_csv(ctx, "fig18_uavs.csv", ["uavs", "timestep", "episode_return"], rows)
    png = save_figure(fig, ctx, "fig18.png", f"masked PPO, LeNet, {steps} steps each, no warm start")
    return [Figure("fig18", "Rewards vs number of UAVs", "more UAVs converge faster",
                   "; ".join(f"{n} UAVs: {a:.2f} -> {b:.2f}" for n, (a, b) in out.items() if a is not None),
                   "n/a", "training (MaskablePPO)", [png, f1],
                   "returns are minus latency, which differs with the swarm, so levels are not comparable "
                   "across sizes; see the curves' shape", {"trend": {str(k): v for k, v in out.items()}})]


def fig19(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run, smooth

    steps = steps_for(ctx, 15_000)
    sc3 = make_scenario(net="lenet", uavs=3, seed=ctx.seed)
    run = Run(sc3, seed=ctx.seed).learn(steps)
    run.switch(dataclasses.replace(sc3, uavs=4), "4 UAVs (one joins)").learn(steps)
    run.switch(sc3, "3 UAVs (one leaves)").learn(steps)
    f1 = figure_csv(ctx, "fig19_dynamic.csv", ["timestep", "episode_return"], [[t, r] for t, r, _ in run.curve])
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    t, m = smooth(run.curve, 60)
    ax.plot(t, m)
    for at, label in run.phases:
        ax.axvline(at, color="gray", ls=":")
        ax.text(at, ax.get_ylim()[1], label, fontsize=7, va="top")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    png = save_figure(fig, ctx, "fig19.png", f"one masked PPO policy, LeNet, {steps} steps per phase; the observation "
                                        "pads to 8 UAVs so the same network serves 3 and 4")
    phase_means = []
    bounds = [p[0] for p in run.phases] + [run.model.num_timesteps]
    for a, b in zip(bounds, bounds[1:]):
        seg = [r for tt, r, _ in run.curve if a <= tt < b]
        phase_means.append((float(np.mean(seg[:max(1, len(seg) // 5)])) if seg else None,
                            float(np.mean(seg[-max(1, len(seg) // 5):])) if seg else None))
    return [Figure("fig19", "Re-convergence when a UAV joins or leaves",
                   "rewards drop when the swarm changes, then re-converge quickly",
                   "; ".join(f"{lab}: {a:.2f} -> {b:.2f}" for (_, lab), (a, b) in zip(run.phases, phase_means)
                             if a is not None), "n/a", "training (MaskablePPO)", [png, f1],
                   data={"phases": phase_means})]
