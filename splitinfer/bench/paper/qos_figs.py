"""Figs 14 and 15: hot-cell coverage (the paper's QoS) against S_f, beside the two demand
baselines (:mod:`splitinfer.bench.qos_rewards`), and the QoS reward's own convergence at S_f = 1,
from agents trained on the paper's MDP."""
from __future__ import annotations

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario
from splitinfer.bench.paper.training_figs import episodes_for, respect_over_slots, steps_for, masked_policy

#: the reward shapes of Fig. 14, with their legend labels
SHAPES = {"paper": "ours: S_f / (1 + uncovered), eq. 15", "linear": "linear demand [liu2020path]",
          "sigmoid": "sigmoid demand [chang2021multi]"}


def fig14_15(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run

    values = [0.0, 1.0] if ctx.quick else [0.0, 0.5, 1.0, 2.0]
    steps = steps_for(ctx, 20_000)
    episodes = episodes_for(ctx)
    sc = make_scenario(net="alexnet", uavs=5, seed=ctx.seed)
    cov: dict[str, dict[float, float]] = {shape: {} for shape in SHAPES}
    runs = {}
    for sf in values:
        for shape in SHAPES:
            if sf == 0 and shape != "paper":  # S_f = 0 removes every QoS term: one MDP for all three
                cov[shape][sf] = cov["paper"][sf]
                continue
            ctx.say(f"training unmasked PPO on the paper's MDP, QoS term {shape}, S_f = {sf}")
            run = runs[(shape, sf)] = Run(sc, masked=False, env="paper", seed=ctx.seed, s_f=sf, qos=shape).learn(steps)
            cov[shape][sf] = run.check(episodes)["hot_coverage"]
    masked = respect_over_slots(masked_policy(sc), sc, episodes, ctx.seed)["hot_coverage"]
    f1 = figure_csv(ctx, "fig14_qos.csv", ["s_f", "qos_reward", "hot_coverage_unmasked"],
              [[sf, shape, cov[shape][sf]] for shape in SHAPES for sf in values])
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for (shape, label), mark in zip(SHAPES.items(), ("-o", "--s", ":^")):
        ax.plot(values, [cov[shape][v] for v in values], mark, label=f"unmasked PPO, {label}")
    ax.axhline(masked, color="tab:green", ls="--", lw=1, label="masked (coverage is a mask)")
    ax.set_xlabel("QoS coefficient S_f")
    ax.set_ylabel("slots with every hot cell covered")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7)
    png = save_figure(fig, ctx, "fig14.png", f"AlexNet, 5 UAVs, {steps} steps per run, {episodes} fresh slots; "
                                       "baselines: our reading of their demand models (qos_rewards.py)")
    top = values[-1]
    beats = all(cov["paper"][top] >= cov[b][top] for b in ("linear", "sigmoid"))
    own = _coverage_agrees(cov["paper"], values)
    ours = (", ".join(f"S_f={k:g}: {v:.2f}" for k, v in cov["paper"].items())
            + f"; at S_f = {top:g} linear {cov['linear'][top]:.2f}, sigmoid {cov['sigmoid'][top]:.2f}"
            + f"; masked agent {masked:.2f}")
    fig14 = Figure("fig14", "Hot-cell coverage (QoS) vs S_f, beside the demand baselines",
                   "about 0.56 at S_f = 0, all hot cells at S_f = 1; better than the sigmoid and linear "
                   "demand baselines as S_f grows",
                   ours, own if beats else ("partly" if own == "yes" else "no"), "training (PPO, paper MDP)",
                   [png, f1],
                   "unmasked coverage is what each trained agent reached in this many steps; with masks "
                   "coverage is a constraint and always holds. The baselines' papers model ground users' "
                   "demand, not hot cells: ours replaces only the QoS term of the same MDP by their shapes",
                   data={"coverage": {str(k): v for k, v in cov["paper"].items()},
                         "baselines": {s: {str(k): v for k, v in cov[s].items()} for s in ("linear", "sigmoid")},
                         "masked": masked})
    return [fig14, _fig15(ctx, runs[("paper", 1.0)], steps)]


def _fig15(ctx: Ctx, run, steps: int) -> Figure:
    """The QoS term's return per episode while the S_f = 1 agent of Fig. 14 trained."""
    from splitinfer.bench.training_runs import smooth, trend

    curve = run.qos_curve
    f1 = figure_csv(ctx, "fig15_qos_reward.csv", ["timestep", "qos_return", "hot_cells_covered"],
              [list(c) for c in curve])
    hot = len(run.scenario.hot_cells) or run.scenario.n_hot_cells
    full = sum(1.0 / (1 + hot - k) for k in range(1, hot + 1))  # eq. 15 summed as each hot cell is covered
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    t, q = smooth([(c[0], c[1], 0) for c in curve])
    t2, f = smooth([(c[0], c[2], 0) for c in curve])
    ax.plot(t, q, label="QoS reward per episode (R_Omega summed)")
    ax.plot(t2, f, label="fraction of hot cells covered")
    ax.set_xlabel("environment steps")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    png = save_figure(fig, ctx, "fig15.png", f"AlexNet, 5 UAVs, unmasked PPO on the paper's MDP, S_f = 1, {steps} steps; "
                                       "moving average")
    q0, q1 = trend([(c[0], c[1], 0) for c in curve])
    c0, c1 = trend([(c[0], c[2], 0) for c in curve])
    if c1 is None:
        agree, ours = "n/a", f"only {len(curve)} episode(s) finished in {steps} steps"
    else:
        agree = "yes" if c1 >= 0.95 and c1 >= c0 else ("partly" if c1 > c0 else "no")
        ours = (f"QoS reward per episode {q0:.2f} -> {q1:.2f}; hot cells covered {c0:.2f} -> {c1:.2f} "
                f"(first and last fifth of {len(curve)} episodes)")
    return Figure("fig15", "Convergence of the QoS reward (AlexNet, S_f = 1)",
                  "the QoS reward converges to 1: the swarm serves every hot cell", ours, agree,
                  "training (PPO, paper MDP)", [png, f1],
                  f"with {hot} hot cells eq. 15 summed over a full cover is worth {full:.2f} per slot at S_f = 1 "
                  "(each UAV landing on a hot cell earns S_f / (1 + still uncovered)), not 1; the fraction of "
                  "hot cells covered is the quantity that can reach 1",
                  data={"qos": [q0, q1], "covered": [c0, c1], "episodes": len(curve), "full_cover_qos": full})


def _coverage_agrees(cov: dict, values: list) -> str:
    """Paper: coverage grows with S_f, from about 0.56 at S_f = 0 to full coverage at S_f = 1:
    "yes" when it never falls as S_f grows and reaches 0.9, "partly" when it never falls and rises
    but stays below, "no" otherwise (:func:`splitinfer.bench.paper.verdicts.trend`)."""
    from splitinfer.bench.paper.verdicts import trend

    rising = trend([cov[v] for v in values], falling=False)
    at1 = max(v for k, v in cov.items() if k >= 1.0)
    if rising != "yes":
        return "no"
    return "yes" if at1 >= 0.9 else "partly"
