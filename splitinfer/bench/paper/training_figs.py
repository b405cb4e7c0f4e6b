"""Figs 4-8 and 17-19 from short training runs (:mod:`splitinfer.bench.training_runs`) and checks of their agents."""
from __future__ import annotations

import dataclasses

import numpy as np

from splitinfer.core.config import Scenario

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario


def steps_for(ctx: Ctx, full: int) -> int:
    return 768 if ctx.quick else full


def episodes_for(ctx: Ctx, full: int = 200) -> int:
    return 10 if ctx.quick else full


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


def fig08(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run

    nets = ["lenet", "alexnet", "vgg16"]
    steps = steps_for(ctx, 20_000)
    episodes = episodes_for(ctx)
    rows, res = [], {}
    for net in nets:
        sc = make_scenario(net=net, uavs=5, seed=ctx.seed)
        served = masked_policy(sc)
        masked = respect_over_slots(served, sc, episodes, ctx.seed)
        ctx.say(f"training unmasked PPO on the paper's MDP, {net}, {steps} steps")
        unmasked = Run(sc, masked=False, env="paper", seed=ctx.seed).learn(steps).check(episodes)
        res[net] = (masked, unmasked)
        rows.append([net, f"masked {served} (bundled)", masked["respect_requests"], masked["respect_steps"], episodes])
        rows.append([net, f"unmasked ppo, paper MDP, {steps} steps", unmasked["respect_requests"],
                     unmasked["respect_steps"], episodes])
    f1 = figure_csv(ctx, "fig08_respect.csv", ["net", "agent", "respect_requests", "respect_steps", "episodes"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    x = np.arange(len(nets))
    paper = [96.45, 91.23, 82.50]
    ax.bar(x - 0.27, paper, 0.27, label="paper", color="lightgray")
    ax.bar(x, [100 * res[n][0]["respect_requests"] for n in nets], 0.27, label="ours, masked (requests)")
    ax.bar(x + 0.27, [100 * res[n][1]["respect_steps"] for n in nets], 0.27, label="ours, unmasked (steps)")
    ax.set_xticks(x, nets)
    ax.set_ylabel("constraints respected (%)")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("fig08: constraint respect per net", fontsize=9)
    png = save_figure(fig, ctx, "fig08.png", f"{episodes} fresh random slots per net; unmasked agent trained {steps} steps")
    um = "; ".join(f"{n} {100 * res[n][1]['respect_steps']:.1f} % of steps, {100 * res[n][1]['respect_requests']:.1f} "
                   "% of requests" for n in nets)
    return [Figure("fig08", "Constraint respect per net", "96.45 / 91.23 / 82.50 % for LeNet / AlexNet / VGG16",
                   "masked: " + " / ".join(f"{100 * res[n][0]['respect_requests']:.0f} %" for n in nets)
                   + f" of requests (by construction: masks make violations unreachable); unmasked: {um}",
                   "partly", "bundled policy + training (PPO, paper MDP)", [png, f1],
                   "the paper's 'accuracy' is undefined; we give per step and per request (a request counts "
                   "only if all its steps and the formation are legal)",
                   {n: {"masked": res[n][0], "unmasked": res[n][1]} for n in nets})]


def masked_policy(scenario: Scenario) -> str:
    """The bundled masked policy a figure serves: PPO's own plan where a PPO policy fits the
    scenario, else the imitation policy's (named so in the figure's rows)."""
    from planner.policy.serving import find_bundled

    return "ppo-raw" if find_bundled("ppo", scenario) is not None else "imitation-raw"


def respect_over_slots(name: str, scenario: Scenario, episodes: int, seed: int) -> dict:
    from planner.planners.registry import make_planner
    from planner.evaluation.episodes import sample_slot
    from planner.evaluation.respect import respect

    planner = make_planner(name, scenario)
    total, covered = None, 0
    for ep in range(episodes):
        state = sample_slot(scenario, np.random.default_rng([seed, 20_000, ep]))
        r = respect(state, planner.plan(state))
        covered += r.hot_covered
        total = r if total is None else total + r
    return {"respect_requests": total.requests_ok / max(total.requests, 1),
            "respect_steps": total.steps_ok / max(total.steps, 1), "hot_coverage": covered / episodes}


def fig17(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run

    steps = steps_for(ctx, 20_000)
    episodes = episodes_for(ctx)
    sc = make_scenario(net="lenet", uavs=5, seed=ctx.seed)
    rows, res = [], {}
    for algo in ("ppo", "a2c"):
        served = respect_over_slots(f"{algo}-raw", sc, episodes, ctx.seed)
        ctx.say(f"training unmasked {algo} on LeNet for {steps} steps")
        run = Run(sc, algo=algo, masked=False, seed=ctx.seed).learn(steps)
        raw = run.check(episodes)
        res[algo] = (served, raw, run.curve)
        rows.append([algo, "bundled, served with masks", served["respect_requests"], served["respect_steps"]])
        rows.append([algo, f"unmasked, {steps} steps", raw["respect_requests"], raw["respect_steps"]])
    f1 = figure_csv(ctx, "fig17_ppo_a2c.csv", ["algo", "agent", "respect_requests", "respect_steps"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(2)
    ax.bar(x - 0.27, [94, 88], 0.27, label="paper", color="lightgray")
    ax.bar(x, [100 * res[a][0]["respect_requests"] for a in ("ppo", "a2c")], 0.27, label="ours, masked")
    ax.bar(x + 0.27, [100 * res[a][1]["respect_steps"] for a in ("ppo", "a2c")], 0.27, label="ours, unmasked (steps)")
    ax.set_xticks(x, ["PPO", "A2C"])
    ax.set_ylabel("constraints respected (%)")
    ax.legend(fontsize=7, loc="lower left")
    png = save_figure(fig, ctx, "fig17.png", f"LeNet, 5 UAVs, {episodes} fresh slots; unmasked agents trained {steps} steps")
    p, a = res["ppo"][1]["respect_steps"], res["a2c"][1]["respect_steps"]
    return [Figure("fig17", "PPO vs A2C constraint respect", "PPO 94 %, A2C 88 %",
                   f"masked: both {100 * res['ppo'][0]['respect_requests']:.0f} / "
                   f"{100 * res['a2c'][0]['respect_requests']:.0f} %; unmasked after {steps} steps: PPO "
                   f"{100 * p:.1f} %, A2C {100 * a:.1f} % of steps",
                   "yes" if p > a + 0.02 else ("partly" if p > a else "no"), "bundled policies + training", [png, f1],
                   "one seed per agent: a difference under 2 points of steps is counted as a tie",
                   data={"ppo_unmasked_steps": p, "a2c_unmasked_steps": a})]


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
