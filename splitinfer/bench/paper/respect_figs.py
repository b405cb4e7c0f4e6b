"""Figs 8 and 17: constraint respect (the paper's "accuracy") of agents trained on the paper's MDP
to convergence (:mod:`splitinfer.bench.paper.rl_runs`), with the paper's reward and with ours
(:data:`~splitinfer.bench.paper.rl_runs.SHOWN`), beside the bundled masked policies."""
from __future__ import annotations

import numpy as np

from splitinfer.core.config import Scenario

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, episodes_for, figure_csv, make_scenario, save_figure, trained_line
from splitinfer.bench.paper.rl_runs import LABELS, SHORT, SHOWN, paper_run, run_steps

NETS = ["lenet", "alexnet", "vgg16"]
#: the paper's Fig. 8 accuracy per net (%)
PAPER_FIG8 = {"lenet": 96.45, "alexnet": 91.23, "vgg16": 82.50}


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


def _pct(d: dict) -> str:
    return (f"{100 * d['respect_steps']:.1f} % of steps, {100 * d['respect_requests']:.1f} % of requests, "
            f"{100 * d['legal_layers']:.0f} % of layers legal, formation legal in {100 * d['legal_formation']:.0f} %, "
            f"coverage {d['hot_coverage']:.2f}")


def budget(ctx: Ctx) -> str:
    """The training budget of each MDP, as a figure's note says it."""
    return ", ".join(f"{SHORT[v]} {run_steps(ctx, v):,} steps" for v in SHOWN)


def fig08(ctx: Ctx) -> list[Figure]:
    episodes = episodes_for(ctx)
    rows, res, trained = [], {}, []
    for net in NETS:
        sc = make_scenario(net=net, uavs=5, seed=ctx.seed)
        served = masked_policy(sc)
        trained.append(trained_line(served, sc) + f" (on {net})")
        res[net] = {"masked": respect_over_slots(served, sc, episodes, ctx.seed)}
        rows.append([net, f"masked {served} (bundled)", res[net]["masked"]["respect_requests"],
                     res[net]["masked"]["respect_steps"], res[net]["masked"]["hot_coverage"], "", "", episodes, "", "",
                     ""])
        for variant in SHOWN:
            r = paper_run(ctx, net, variant)
            res[net][variant] = r.summary()
            rows.append([net, f"unmasked ppo, {LABELS[variant]}", r.check["respect_requests"], r.check["respect_steps"],
                         r.check["hot_coverage"], r.check["legal_layers"], r.check["legal_formation"], episodes, r.steps,
                         r.plateau, round(r.seconds, 1)])
    f1 = figure_csv(ctx, "fig08_respect.csv", ["net", "agent", "respect_requests", "respect_steps", "hot_coverage",
                                               "legal_layers", "legal_formation", "episodes", "train_steps",
                                               "plateau_step", "train_s"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(7.2, 3.8))
    x = np.arange(len(NETS))
    bars = [("paper", [PAPER_FIG8[n] for n in NETS], "lightgray"),
            ("ours, masked (requests)", [100 * res[n]["masked"]["respect_requests"] for n in NETS], "tab:green")]
    for variant, (c1, c2) in zip(SHOWN, (("tab:blue", "navy"), ("tab:orange", "tab:red"))):
        bars.append((f"unmasked, {SHORT[variant]}: layers legal", [100 * res[n][variant]["legal_layers"] for n in NETS],
                     c1))
        bars.append((f"unmasked, {SHORT[variant]}: requests", [100 * res[n][variant]["respect_requests"] for n in NETS],
                     c2))
    _bars(ax, bars)
    ax.set_xticks(x, NETS)
    ax.set_title("fig08: constraint respect per net, agents trained on the paper's MDP", fontsize=9)
    png = save_figure(fig, ctx, "fig08.png", f"{episodes} fresh random slots per bar; unmasked PPO from scratch, "
                                             f"{budget(ctx)} per agent; a request counts only if all its steps and "
                                             "the formation are legal")
    ours = ("masked: " + " / ".join(f"{100 * res[n]['masked']['respect_requests']:.0f} %" for n in NETS)
            + " of requests (by construction: masks make violations unreachable); unmasked PPO, "
            + f"{LABELS['paper']}: " + "; ".join(f"{n} {_pct(res[n]['paper'])}" for n in NETS)
            + f"; {LABELS['ours']}: " + "; ".join(f"{n} {_pct(res[n]['ours'])}" for n in NETS))
    close = all(100 * res[n]["paper"]["respect_requests"] >= PAPER_FIG8[n] - 10 for n in NETS)
    ours_close = all(100 * res[n]["ours"]["respect_requests"] >= PAPER_FIG8[n] - 10 for n in NETS)
    runs = "; ".join(f"{n} {SHORT[v]}: {paper_run(ctx, n, v).trained()}" for n in NETS for v in SHOWN)
    return [Figure("fig08", "Constraint respect per net", "96.45 / 91.23 / 82.50 % for LeNet / AlexNet / VGG16",
                   ours, "yes" if close else ("partly" if ours_close else "no"),
                   "bundled policy + training (PPO, paper MDP, converged)", [png, f1],
                   "the paper's 'accuracy' is undefined; we give per step and per request (a request counts only if "
                   "all its steps and the formation are legal, the formation covering every hot cell), and the "
                   "paper's own check per layer (all N steps of the layer keep Cons1-3: exactly one UAV took it and "
                   "it fits); agree is judged per request, within 10 points of the paper's, for the paper's MDP "
                   "(\"partly\" when only ours gets there). Why the paper's reward stops short: fig08-reward. "
                   "Training runs (steps, wall time, the step from which the return is flat within its noise): "
                   f"{runs}. Learned planners: "
                   + "; ".join(trained),
                   res)]


def _bars(ax, bars: list) -> None:
    wid = 0.8 / len(bars)
    for k, (label, vals, color) in enumerate(bars):
        ax.bar(np.arange(len(vals)) + (k - (len(bars) - 1) / 2) * wid, vals, wid, label=label, color=color)
    ax.set_ylabel("constraints respected (%)")
    ax.set_ylim(0, 135)  # the legend sits in the band above 100 %, over no bar
    ax.set_yticks(range(0, 101, 20))
    ax.legend(fontsize=6, loc="upper center", ncol=3)


#: fig17's agents: (algorithm, MDP); A2C on ours is left out to keep the suite's budget
FIG17 = [("ppo", "paper"), ("a2c", "paper"), ("ppo", "ours")]


def fig17(ctx: Ctx) -> list[Figure]:
    """PPO against A2C on the paper's MDP (LeNet, 5 UAVs), trained alike, with PPO on ours beside."""
    episodes = episodes_for(ctx)
    rows, res = [], {}
    for algo, variant in FIG17:
        r = paper_run(ctx, "lenet", variant, algo=algo)
        res[f"{algo}/{variant}"] = r.summary()
        rows.append([algo, LABELS[variant], r.check["respect_requests"], r.check["respect_steps"],
                     r.check["legal_layers"], r.check["hot_coverage"], r.steps, r.plateau, round(r.seconds, 1)])
    f1 = figure_csv(ctx, "fig17_ppo_a2c.csv", ["algo", "mdp", "respect_requests", "respect_steps", "legal_layers",
                                               "hot_coverage", "train_steps", "plateau_step", "train_s"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    keys = list(res)
    bars = [("paper (PPO 94, A2C 88)", [94, 88, 0], "lightgray"),
            ("respect per step", [100 * res[k]["respect_steps"] for k in keys], "tab:blue"),
            ("layers legal", [100 * res[k]["legal_layers"] for k in keys], "tab:orange"),
            ("requests", [100 * res[k]["respect_requests"] for k in keys], "tab:red")]
    _bars(ax, bars)
    ax.set_xticks(np.arange(len(keys)), [f"{a.upper()}, {SHORT[v]}" for a, v in FIG17])
    png = save_figure(fig, ctx, "fig17.png", f"LeNet, 5 UAVs, unmasked from scratch, {budget(ctx)} per agent, "
                                             f"{episodes} fresh slots")
    line = "; ".join(f"{a.upper()} on {SHORT[v]}: {_pct(res[f'{a}/{v}'])}" for a, v in FIG17)
    p, a = res["ppo/paper"]["respect_steps"], res["a2c/paper"]["respect_steps"]
    runs = "; ".join(f"{a.upper()} on {SHORT[v]}: {paper_run(ctx, 'lenet', v, algo=a).trained()}" for a, v in FIG17)
    return [Figure("fig17", "PPO vs A2C constraint respect", "PPO 94 %, A2C 88 %", line,
                   "yes" if p > a + 0.02 else ("partly" if p > a else "no"), "training (PPO and A2C, paper MDP, converged)",
                   [png, f1], "one seed per agent: a difference under 2 points of steps is counted as a tie; "
                   f"the verdict compares PPO and A2C on the paper's MDP. Training runs: {runs}",
                   data={"ppo_unmasked_steps": p, "a2c_unmasked_steps": a, **res})]
