"""Figs 14 and 15: hot-cell coverage (the paper's QoS) against S_f, beside the two demand
baselines (:mod:`splitinfer.bench.qos_rewards`) and our variant of the MDP (:data:`splitinfer.bench.paper.rl_runs.VARIANTS`), and the QoS
reward's own convergence at S_f = 1, from agents trained on the paper's MDP to convergence
(:mod:`splitinfer.bench.paper.rl_runs`)."""
from __future__ import annotations

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, episodes_for, figure_csv, make_scenario, save_figure, trained_line
from splitinfer.bench.paper.respect_figs import budget, masked_policy, respect_over_slots
from splitinfer.bench.paper.rl_runs import LABELS, SHORT, paper_run

OURS = "ours"

#: the reward shapes of Fig. 14, with their legend labels
SHAPES = {"paper": "ours: S_f / (1 + uncovered), eq. 15", "linear": "linear demand [liu2020path]",
          "sigmoid": "sigmoid demand [chang2021multi]"}


def fig14_15(ctx: Ctx) -> list[Figure]:
    values = [0.0, 1.0] if ctx.quick else [0.0, 1.0, 2.0]
    steps = budget(ctx)
    episodes = episodes_for(ctx)
    sc = make_scenario(net="alexnet", uavs=5, seed=ctx.seed)
    cov: dict[str, dict[float, float]] = {shape: {} for shape in SHAPES}
    req: dict[str, dict[float, float]] = {"paper": {}, OURS: {}}  # respect per request, paper's QoS shape
    for sf in values:
        for shape in SHAPES:  # S_f = 0 removes every QoS term: one MDP for all three
            r = paper_run(ctx, "alexnet", "paper", s_f=sf, qos="paper" if sf == 0 else shape)
            cov[shape][sf] = r.check["hot_coverage"]
        req["paper"][sf] = paper_run(ctx, "alexnet", "paper", s_f=sf).check["respect_requests"]
        ours = paper_run(ctx, "alexnet", OURS, s_f=sf)
        cov[OURS] = {**cov.get(OURS, {}), sf: ours.check["hot_coverage"]}
        req[OURS][sf] = ours.check["respect_requests"]
    served = masked_policy(sc)
    masked = respect_over_slots(served, sc, episodes, ctx.seed)["hot_coverage"]
    f1 = figure_csv(ctx, "fig14_qos.csv", ["s_f", "constraint_reward", "qos_reward", "hot_coverage_unmasked",
                                           "respect_requests_unmasked"],
                    [[sf, "paper", shape, cov[shape][sf], req["paper"][sf] if shape == "paper" else ""]
                     for shape in SHAPES for sf in values]
                    + [[sf, OURS, "paper", cov[OURS][sf], req[OURS][sf]] for sf in values])
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for (shape, label), mark in zip(SHAPES.items(), ("-o", "--s", ":^")):
        ax.plot(values, [cov[shape][v] for v in values], mark, label=f"unmasked PPO, {label}")
    ax.plot(values, [cov[OURS][v] for v in values], "-D", color="tab:red",
            label=f"unmasked PPO, eq. 15 QoS, {LABELS[OURS]}")
    ax.axhline(masked, color="tab:green", ls="--", lw=1, label="masked (coverage is a mask)")
    ax.set_xlabel("QoS coefficient S_f")
    ax.set_ylabel("slots with every hot cell covered")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7)
    png = save_figure(fig, ctx, "fig14.png", f"AlexNet, 5 UAVs, {steps} per run from scratch, {episodes} fresh "
                                             "slots; baselines: our reading of their demand models (qos_rewards.py)")
    top = values[-1]
    beats = all(cov["paper"][top] >= cov[b][top] for b in ("linear", "sigmoid"))
    own = _coverage_agrees(cov["paper"], values)
    ours = (", ".join(f"S_f={k:g}: {v:.2f}" for k, v in cov["paper"].items())
            + f"; at S_f = {top:g} linear {cov['linear'][top]:.2f}, sigmoid {cov['sigmoid'][top]:.2f}"
            + f"; {LABELS[OURS]}: " + ", ".join(f"S_f={k:g}: {v:.2f}" for k, v in cov[OURS].items())
            + "; requests respecting every constraint, paper's reward: "
            + ", ".join(f"{100 * req['paper'][k]:.0f} %" for k in values) + f", {LABELS[OURS]}: "
            + ", ".join(f"{100 * req[OURS][k]:.0f} %" for k in values) + f"; masked agent {masked:.2f}")
    fig14 = Figure("fig14", "Hot-cell coverage (QoS) vs S_f, beside the demand baselines",
                   "about 0.56 at S_f = 0, all hot cells at S_f = 1; better than the sigmoid and linear "
                   "demand baselines as S_f grows",
                   ours, own if beats else ("partly" if own == "yes" else "no"), "training (PPO, paper MDP)",
                   [png, f1],
                   "unmasked coverage is what each trained agent reached in this many steps; with masks "
                   "coverage is a constraint and always holds. The baselines' papers model ground users' "
                   "demand, not hot cells: ours replaces only the QoS term of the same MDP by their shapes. The "
                   "verdict is on the paper's reward. Training runs (steps, wall time, the step from which the "
                   "return is flat within its noise): "
                   + "; ".join(f"S_f={sf:g} {SHORT[rw]}: {paper_run(ctx, 'alexnet', rw, s_f=sf).trained()}"
                               for sf in values for rw in ("paper", OURS))
                   + f". Learned planner: {trained_line(served, sc)}",
                   data={"coverage": {str(k): v for k, v in cov["paper"].items()},
                         "baselines": {s: {str(k): v for k, v in cov[s].items()} for s in ("linear", "sigmoid")},
                         "ours": {str(k): v for k, v in cov[OURS].items()},
                         "respect_requests": {rw: {str(k): v for k, v in d.items()} for rw, d in req.items()},
                         "masked": masked})
    return [fig14, _fig15(ctx, {rw: paper_run(ctx, "alexnet", rw, s_f=1.0) for rw in ("paper", OURS)}, steps)]


def _fig15(ctx: Ctx, runs: dict, steps: str) -> Figure:
    """The QoS term's return per episode while the S_f = 1 agents of Fig. 14 trained (the
    paper's reward, and ours), and the fraction of hot cells their formations covered."""
    from splitinfer.bench.training_runs import smooth, trend

    rows, res = [], {}
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for (rw, pr), color in zip(runs.items(), ("tab:blue", "tab:red")):
        curve = pr.run.qos_curve
        rows += [[rw, *c] for c in curve]
        t, q = smooth([(c[0], c[1], 0) for c in curve])
        t2, f = smooth([(c[0], c[2], 0) for c in curve])
        ax.plot(t, q, color=color, label=f"QoS reward per episode, {LABELS[rw]}")
        ax.plot(t2, f, color=color, ls="--", label=f"hot cells covered, {LABELS[rw]}")
        res[rw] = (trend([(c[0], c[1], 0) for c in curve]), trend([(c[0], c[2], 0) for c in curve]), len(curve))
    sc = runs["paper"].run.scenario
    hot = len(sc.hot_cells) or sc.n_hot_cells
    full = sum(1.0 / (1 + hot - k) for k in range(1, hot + 1))  # eq. 15 summed as each hot cell is covered
    f1 = figure_csv(ctx, "fig15_qos_reward.csv", ["constraint_reward", "timestep", "qos_return", "hot_cells_covered"],
                    rows)
    ax.set_xlabel("environment steps")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    png = save_figure(fig, ctx, "fig15.png", f"AlexNet, 5 UAVs, unmasked PPO on the paper's MDP, S_f = 1, {steps} "
                                             "from scratch; moving average")
    (q0, q1), (c0, c1), n = res["paper"]
    if c1 is None:
        agree, ours = "n/a", f"only {n} episode(s) finished in {steps}"
    else:
        agree = "yes" if c1 >= 0.95 and c1 >= c0 else ("partly" if c1 > c0 else "no")
        ours = "; ".join(f"{LABELS[rw]}: QoS reward per episode {a[0]:.2f} -> {a[1]:.2f}, hot cells covered "
                         f"{b[0]:.2f} -> {b[1]:.2f} (first and last fifth of {k} episodes)"
                         for rw, (a, b, k) in res.items() if b[1] is not None)
    return Figure("fig15", "Convergence of the QoS reward (AlexNet, S_f = 1)",
                  "the QoS reward converges to 1: the swarm serves every hot cell", ours, agree,
                  "training (PPO, paper MDP, converged)", [png, f1],
                  f"with {hot} hot cells eq. 15 summed over a full cover is worth {full:.2f} per slot at S_f = 1 "
                  "(each UAV landing on a hot cell earns S_f / (1 + still uncovered)), not 1; the fraction of "
                  "hot cells covered is the quantity that can reach 1. The verdict is on the paper's reward. "
                  "Training runs: " + "; ".join(f"{SHORT[rw]}: {pr.trained()}" for rw, pr in runs.items()),
                  data={"qos": [q0, q1], "covered": [c0, c1], "episodes": n, "full_cover_qos": full,
                        "ours": {"qos": list(res[OURS][0]), "covered": list(res[OURS][1]), "episodes": res[OURS][2]}})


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
