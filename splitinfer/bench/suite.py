"""``splitinfer bench --suite paper``: the paper's Figures 4-19 redone with this project's runs.

Every figure is one function below that runs something (the real runtime on one LeNet swarm
started once, planners on the shared cost model, or short training runs), writes one PNG and
one CSV, and returns what the paper claims, what we got and whether they agree. REPORT.md is
generated from those returns; nothing in it is typed by hand. ``--quick`` shrinks every run
(CI: a few minutes); what cannot be done honestly is listed as not done.

The paper's Table 2 bandwidth (1 kHz) makes one AlexNet hop take 16 minutes of modeled time;
figures whose latencies come from the cost model state their preset, and the runtime figures
use the default preset's real clock (20 MHz links).
"""
from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from splitinfer.config import DeviceKind, Scenario
from splitinfer.errors import UserError

from splitinfer.bench.figures import _plt


@dataclass
class Figure:
    key: str  # "fig08"
    title: str
    paper: str  # the paper's claim
    ours: str  # what our runs gave
    agree: str  # "yes" | "no" | "partly" | "n/a"
    backend: str  # what produced the numbers
    files: list[str] = field(default_factory=list)
    notes: str = ""
    data: dict = field(default_factory=dict)  # numbers for tests and the JSON summary
    seconds: float = 0.0  # wall time of the runs behind it


@dataclass
class Ctx:
    out: Path
    quick: bool
    seed: int
    command: str
    swarm: object = None  # a SwarmBench on LeNet, 5 UAVs, opened on first use
    log: object = None

    def say(self, text: str) -> None:
        if self.log:
            self.log(text)


def _csv(ctx: Ctx, name: str, header: list[str], rows: list[list]) -> str:
    with open(ctx.out / name, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return name


def _save(fig, ctx: Ctx, name: str, note: str = "") -> str:
    if note:
        fig.text(0.01, 0.005, note, fontsize=7, color="dimgray", va="bottom")
    fig.tight_layout(rect=(0, 0.03 if note else 0, 1, 1))
    fig.savefig(ctx.out / name, dpi=110)
    _plt().close(fig)
    return name


def _scenario(**over) -> Scenario:
    from splitinfer.defaults import resolve

    return resolve("default", overrides=over)


# --- the real runtime: one LeNet swarm of 5 UAVs for Figs 9, 10 and 16 -----------------------

def _lenet_swarm(ctx: Ctx):
    from splitinfer.bench.runner import BenchConfig, SwarmBench

    if ctx.swarm is None:
        ctx.say("starting one LeNet swarm of 5 UAVs for the runtime figures")
        s = _scenario(net="lenet", uavs=5, seed=ctx.seed)
        ctx.swarm = SwarmBench(BenchConfig(s, ()))
        ctx.swarm.__enter__()
        # one discarded warm-up session (LoadGen's habit): first frames between fresh processes are slow
        _session(ctx, "greedy", dataclasses.replace(s, requests=10, slots=2))
    return ctx.swarm


def _session(ctx: Ctx, name: str, scenario: Scenario, scheme: str = "uniform"):
    """One session of ``name`` on the shared swarm, on a schedule of ``scenario``."""
    from splitinfer.bench.runner import validate_planners, BenchConfig
    from splitinfer.bench.scenarios import make_schedule

    bench = _lenet_swarm(ctx)
    planner = validate_planners(BenchConfig(scenario, (name,)))[name]
    sched = make_schedule(scenario, "single-stream", bench.n_images)
    if scheme == "uniform":  # evenly spaced arrivals issued on time (a constant-rate server)
        sched = dataclasses.replace(sched, issue="at_offset")
    return bench.session(name, planner, sched, scenario=scenario)


def fig09_10(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.runner import reference_planner

    ref = reference_planner()
    counts = [1, 4, 8] if ctx.quick else list(range(1, 26))
    names = ["ppo", ref]
    rows, by = [], {n: {"meas": [], "pred": [], "bytes": [], "pbytes": []} for n in names}
    for n in counts:
        sc = _scenario(net="lenet", uavs=5, seed=ctx.seed, requests=n, slots=1)
        for name in names:
            ses = _session(ctx, name, sc)
            done = [r for r in ses.records if r.status == "completed"]
            meas = sum(r.measured_s for r in done)
            pred = sum(r.predicted_s for r in ses.records)
            sent = sum(sum(r.bytes_sent) for r in done)
            pbytes = sum(r.predicted_bytes for r in ses.records)
            by[name]["meas"].append(meas)
            by[name]["pred"].append(pred)
            by[name]["bytes"].append(sent)
            by[name]["pbytes"].append(pbytes)
            rows.append([n, name, len(done), meas, pred, sent, pbytes])
    f1 = _csv(ctx, "fig09_10_requests.csv", ["requests", "planner", "completed", "cumulative_measured_s",
                                             "cumulative_predicted_s", "shared_bytes_measured",
                                             "shared_bytes_predicted"], rows)
    plt = _plt()
    figs = []
    for key, what, unit, scale, ylab in (("fig09", "meas", "ms", 1e3, "cumulative latency"),
                                          ("fig10", "bytes", "kB", 1e-3, "shared data")):
        fig, ax = plt.subplots(figsize=(6, 3.8))
        for name in names:
            ax.plot(counts, np.array(by[name][what]) * scale, "-o", ms=3, label=f"{name} (measured)")
            alt = "pred" if what == "meas" else "pbytes"
            ax.plot(counts, np.array(by[name][alt]) * scale, "--", lw=1, label=f"{name} (cost model)")
        ax.set_xlabel("requests in the slot")
        ax.set_ylabel(f"{ylab} ({unit})")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        ax.set_title(f"{key}: LeNet, 5 UAVs, learned (ppo) vs reference ({ref}); real runtime", fontsize=9)
        figs.append(_save(fig, ctx, f"{key}.png", "real runtime, default preset (20 MHz, real clock), one swarm"))
    gap_m = by["ppo"]["meas"][-1] / by[ref]["meas"][-1] - 1 if by[ref]["meas"][-1] else None
    gap_p = by["ppo"]["pred"][-1] / by[ref]["pred"][-1] - 1 if by[ref]["pred"][-1] else None
    grows = all(b >= a * 0.999 for a, b in zip(by["ppo"]["pred"], by["ppo"]["pred"][1:]))
    top = counts[-1]
    return [
        Figure("fig09", "Learned vs reference: latency as requests grow (LeNet, 5 UAVs)",
               "the gap is negligible for few requests and grows to 40 % at 25 requests",
               f"at {top} requests ppo's cumulative latency is {_pct(gap_p)} above {ref}'s on the cost model and "
               f"{_pct(gap_m)} measured; cumulative latency grows with requests: {'yes' if grows else 'no'}",
               "yes" if gap_p is not None and gap_p >= 0.2 else "no", "real runtime (LeNet swarm) + cost model",
               [figs[0], f1], "our learned planner is polished by the same queue-aware search as the reference, "
               "so a 40 % gap does not appear; LeNet's sub-millisecond stages make measured latencies noisy on "
               "a busy 2-core host (see the README's fidelity section)",
               {"counts": counts, "ppo_pred": by["ppo"]["pred"], "ref_pred": by[ref]["pred"],
                "ppo_meas": by["ppo"]["meas"], "ref_meas": by[ref]["meas"]}),
        Figure("fig10", "Learned vs reference: shared data as requests grow (LeNet, 5 UAVs)",
               "shared data of the learned agent exceeds the reference's increasingly with requests",
               f"at {top} requests: ppo {by['ppo']['bytes'][-1] / 1e3:.1f} kB, {ref} {by[ref]['bytes'][-1] / 1e3:.1f} kB "
               "sent over Zenoh (bytes counted by senders; equal to the cost model's)",
               "n/a", "real runtime (LeNet swarm)", [figs[1], f1],
               "the paper optimises latency, not bytes; either planner may share more",
               {"ppo_bytes": by["ppo"]["bytes"], "ref_bytes": by[ref]["bytes"]}),
    ]


def fig16(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.metrics import planner_row

    names = ["ppo", "static", "greedy", "random"]
    n_req, slots = (20, 4) if ctx.quick else (200, 20)
    sc = _scenario(net="lenet", uavs=5, seed=ctx.seed, requests=n_req, slots=slots)
    rows = []
    for name in names:
        ses = _session(ctx, name, sc)
        rows.append(planner_row(name, [ses], sc.slot_s))
    f1 = _csv(ctx, "fig16_planners.csv", ["planner", "completed", "measured_mean_s", "predicted_mean_s",
                                          "measured_p90_s", "shared_mb"],
              [[r["planner"], r["completed"], r["measured_mean_s"], r["predicted_mean_s"], r["measured_p90_s"],
                r["shared_mb"]] for r in rows])
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [1e3 * (r["measured_mean_s"] or 0) for r in rows], 0.4, label="measured")
    ax.bar(x + 0.2, [1e3 * (r["predicted_mean_s"] or 0) for r in rows], 0.4, label="cost model")
    ax.set_xticks(x, [r["planner"] for r in rows])
    ax.set_ylabel("mean latency per request (ms)")
    ax.legend(fontsize=8)
    ax.set_title(f"fig16: LeNet, 5 UAVs, {n_req} requests over {slots} slots", fontsize=9)
    png = _save(fig, ctx, "fig16.png", "real runtime, default preset (real clock), one swarm for every planner")
    pred = {r["planner"]: r["predicted_mean_s"] for r in rows}
    meas = {r["planner"]: r["measured_mean_s"] for r in rows}
    best_p = min(pred, key=lambda k: pred[k] or 1e9)
    best_m = min(meas, key=lambda k: meas[k] or 1e9)
    return [Figure("fig16", "Ours vs static paths (OULD) vs greedy vs random",
                   "ours has the lowest latency; OULD (static) next, then greedy; random worst",
                   f"lowest predicted: {best_p}; lowest measured: {best_m}; random measured "
                   f"{1e3 * (meas['random'] or 0):.2f} ms vs ppo {1e3 * (meas['ppo'] or 0):.2f} ms per request",
                   "yes" if best_p == "ppo" and best_m == "ppo" else "partly",
                   "real runtime (LeNet swarm)", [png, f1],
                   "without interference the tightest formation covering the hot cells is best, so moving "
                   "UAVs gains little over static paths; differences between ppo, static and greedy are small",
                   {"predicted": pred, "measured": meas})]


# --- the cost model -------------------------------------------------------------------------

def _plan_runs(planner_name: str, scenario: Scenario, kinds: list[DeviceKind] | None = None):
    """Slots of the seeded workload planned by ``planner_name`` and scored (custom kinds allowed)."""
    from planner.registry import make_planner
    from splitinfer.costs import net_profile
    from splitinfer.plan import SwarmState, UavState, evaluate
    from splitinfer.workload import make_workload

    planner = make_planner(planner_name, scenario)
    profile = net_profile(scenario.net)
    w = make_workload(scenario, 1)
    kinds = kinds or scenario.device_kinds()
    cells = dict(w.start_cells)
    out = []
    for slot in range(scenario.slots):
        state = SwarmState(scenario, profile, slot, tuple(UavState(u, kinds[u], cells[u]) for u in range(scenario.uavs)),
                           w.hot_cells, w.slot_requests(slot))
        plan = planner.plan(state)
        out.append((state, plan, evaluate(state, plan)))
        cells = {u: plan.positions.get(u, cells[u]) for u in cells}
    return out


def fig11(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.runner import reference_planner

    names = ["greedy"] if ctx.quick else ["greedy", reference_planner()]
    seeds = [ctx.seed] if ctx.quick else [ctx.seed + k for k in range(2)]
    rows, tot = [], {}
    for kind in ("rpi-560", "rpi-512", "rpi-256"):
        for n in (10, 20):
            for name in names:
                vals = []
                for sd in seeds:
                    sc = _scenario(net="alexnet", uavs=5, devices=kind, requests=n, slots=5, seed=sd)
                    runs = _plan_runs(name, sc)
                    vals.append(sum(rc.predicted_s for _, _, cost in runs for rc in cost.requests.values()))
                tot[(kind, n, name)] = float(np.mean(vals))
                rows.append([kind, n, name, tot[(kind, n, name)], tot[(kind, n, name)] / n])
    f1 = _csv(ctx, "fig11_devices.csv", ["device", "requests", "planner", "total_latency_s", "per_request_s"], rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(2)
    for k, kind in enumerate(("rpi-560", "rpi-512", "rpi-256")):
        ax.bar(x + (k - 1) * 0.25, [tot[(kind, n, names[0])] for n in (10, 20)], 0.25, label=f"e = {kind[4:]}e6")
    ax.set_xticks(x, ["10 requests", "20 requests"])
    ax.set_ylabel("total latency of the batch (s)")
    ax.legend(fontsize=8)
    ax.set_title(f"fig11: AlexNet, 5 identical UAVs, planner {names[0]}", fontsize=9)
    png = _save(fig, ctx, "fig11.png", "cost model (FIFO-queued latency), default preset (20 MHz)")
    r560, r256 = tot[("rpi-560", 20, names[0])], tot[("rpi-256", 20, names[0])]
    return [Figure("fig11", "Total latency of batches for e = 560 / 512 / 256",
                   "10 requests: 2.6 s (e=560) and 5.34 s (e=256); 20 requests: 5.22 s and 10.68 s (0.26 and 0.53 s "
                   "per request); 512 close to 560",
                   f"AlexNet, 20 requests: {r560:.1f} s (e=560), {tot[('rpi-512', 20, names[0])]:.1f} s (512), "
                   f"{r256:.1f} s (256); ratio 256/560 = {r256 / r560:.2f} (paper 2.05)",
                   "partly", "cost model (planner runs)", [png, f1],
                   "the trend and the ratio agree (compute dominates: 560/256 = 2.19); the paper's absolute "
                   "0.26 s per request is below AlexNet's compute alone (1.28 s at 560e6 mults/s) and far above "
                   "LeNet's (1.2 ms), so no net of the paper gives its numbers",
                   {"total": {f"{k[0]}/{k[1]}/{k[2]}": v for k, v in tot.items()}})]


def fig12(ctx: Ctx) -> list[Figure]:
    budgets = [160, 256, 512] if ctx.quick else [160, 192, 224, 256, 320, 384, 448, 512]
    modes = ["resident", "per_request"]
    rows, shared = [], {m: [] for m in modes}
    base = _scenario(net="alexnet", uavs=5, seed=ctx.seed, requests=12, slots=3)
    for mode in modes:
        for mib in budgets:
            sc = dataclasses.replace(base, memory_mode=mode)
            kinds = [DeviceKind(k.name, k.mults_per_s, mib << 20) for k in sc.device_kinds()]
            runs = _plan_runs("greedy", sc, kinds)
            b = sum(c.total_shared_bytes for _, _, c in runs)
            ok = all(c.feasible for _, _, c in runs)
            shared[mode].append(b)
            rows.append([mode, mib, b, ok])
    f1 = _csv(ctx, "fig12_memory.csv", ["memory_mode", "budget_mib", "shared_bytes", "feasible"], rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for mode in modes:
        ax.plot(budgets, np.array(shared[mode]) / 1e6, "-o", ms=3, label={"resident": "weights loaded once per UAV",
                                                                          "per_request": "eq. 8a literally (per request)"}[mode])
    ax.set_xlabel("weight memory per UAV (MiB)")
    ax.set_ylabel("shared data, 12 requests (MB)")
    ax.legend(fontsize=8)
    ax.set_title("fig12: AlexNet, 5 UAVs, planner greedy", fontsize=9)
    png = _save(fig, ctx, "fig12.png", "cost model (planner runs), default preset")
    dec = {m: shared[m][0] >= shared[m][-1] for m in modes}
    return [Figure("fig12", "Shared data vs memory capacity (AlexNet)",
                   "more memory, less shared data",
                   f"shared data from {shared['resident'][0] / 1e6:.2f} MB at {budgets[0]} MiB to "
                   f"{shared['resident'][-1] / 1e6:.2f} MB at {budgets[-1]} MiB (weights once per UAV); "
                   f"{shared['per_request'][0] / 1e6:.2f} to {shared['per_request'][-1] / 1e6:.2f} MB (eq. 8a literal)",
                   "yes" if all(dec.values()) else "partly", "cost model (planner runs)", [png, f1],
                   "once a UAV can hold the whole net (244 MB of weights) memory stops forcing splits; the "
                   "compute cap per slot and latency still do",
                   {"budgets": budgets, "shared": shared})]


def fig13(ctx: Ctx) -> list[Figure]:
    grids = [(3, 3), (5, 5), (7, 7)] if ctx.quick else [(3, 3), (4, 4), (5, 5), (6, 6), (7, 7), (8, 8)]
    rows, mins = [], {"fixed": [], "scaled": []}
    for rows_, cols in grids:
        cells = rows_ * cols
        for rule in ("fixed", "scaled"):
            hot = 2 if rule == "fixed" else max(1, round(cells / 10))
            found = None
            for n in range(1, 11):
                try:
                    sc = _scenario(net="lenet", uavs=n, seed=ctx.seed, requests=5, slots=1, n_hot_cells=hot,
                                   **{"grid.rows": rows_, "grid.cols": cols})
                except UserError:
                    continue  # fewer UAVs than hot cells: the scenario itself is refused
                runs = _plan_runs("greedy", sc)
                if all(c.feasible for _, _, c in runs):
                    found = n
                    break
            mins[rule].append(found)
            rows.append([cells, rule, hot, found])
    f1 = _csv(ctx, "fig13_min_uavs.csv", ["cells", "hot_cells_rule", "hot_cells", "min_uavs"], rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    xs = [r * c for r, c in grids]
    ax.plot(xs, mins["fixed"], "-o", label="2 hot cells")
    ax.plot(xs, mins["scaled"], "-s", label="one hot cell per 10 cells")
    ax.set_xlabel("cells in the grid")
    ax.set_ylabel("fewest UAVs respecting every constraint")
    ax.legend(fontsize=8)
    ax.set_title("fig13: LeNet, 5 requests, planner greedy", fontsize=9)
    png = _save(fig, ctx, "fig13.png", "cost model (planner runs), default preset")
    flat = len(set(mins["fixed"])) == 1
    return [Figure("fig13", "Minimum UAVs vs number of cells (LeNet, 5 requests)",
                   "the more cells, the more UAVs are needed",
                   f"with 2 hot cells the minimum is {mins['fixed']} over {xs} cells; with hot cells growing with "
                   f"the area it is {mins['scaled']}",
                   "no" if flat else "partly", "cost model (planner runs)", [png, f1],
                   "in the paper's own model cells add no constraint: the minimum is the number of hot cells "
                   "(one UAV must cover each, 8h) or the compute cap; only hot cells that grow with the area "
                   "make it grow",
                   {"cells": xs, "fixed": mins["fixed"], "scaled": mins["scaled"]})]


# --- training runs --------------------------------------------------------------------------

def _steps(ctx: Ctx, full: int) -> int:
    return 768 if ctx.quick else full


def _episodes(ctx: Ctx, full: int = 200) -> int:
    return 10 if ctx.quick else full


def fig04_07(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run, smooth, trend

    nets = ["lenet", "alexnet", "vgg16"]
    steps = _steps(ctx, 20_000)
    runs, rows = {}, []
    for net in nets:
        ctx.say(f"training masked PPO on {net} for {steps} steps (reward convergence)")
        runs[net] = Run(_scenario(net=net, uavs=5, seed=ctx.seed), seed=ctx.seed).learn(steps)
        rows += [[net, t, r, l] for t, r, l in runs[net].curve]
    f1 = _csv(ctx, "fig04_07_rewards.csv", ["net", "timestep", "episode_return", "episode_length"], rows)
    plt = _plt()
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
    png = _save(fig, ctx, "fig04_06.png", f"masked PPO on splitinfer/Layer-v0, Table 2 hyperparameters, {steps} steps, "
                                          "no imitation warm start")
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for net in nets:
        t, m = smooth(runs[net].curve)
        ax.plot(t, -m, label=net)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("latency penalty per episode")
    ax.legend(fontsize=8)
    png7 = _save(fig, ctx, "fig07.png", "the per-layer env's reward is minus the queued latency, so penalty = -return")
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
    steps = _steps(ctx, 20_000)
    episodes = _episodes(ctx)
    rows, res = [], {}
    for net in nets:
        sc = _scenario(net=net, uavs=5, seed=ctx.seed)
        masked = _respect_over_slots("ppo-raw", sc, episodes, ctx.seed)
        ctx.say(f"training unmasked PPO on the paper's MDP, {net}, {steps} steps")
        unmasked = Run(sc, masked=False, env="paper", seed=ctx.seed).learn(steps).check(episodes)
        res[net] = (masked, unmasked)
        rows.append([net, "masked ppo (bundled)", masked["respect_requests"], masked["respect_steps"], episodes])
        rows.append([net, f"unmasked ppo, paper MDP, {steps} steps", unmasked["respect_requests"],
                     unmasked["respect_steps"], episodes])
    f1 = _csv(ctx, "fig08_respect.csv", ["net", "agent", "respect_requests", "respect_steps", "episodes"], rows)
    plt = _plt()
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
    png = _save(fig, ctx, "fig08.png", f"{episodes} fresh random slots per net; unmasked agent trained {steps} steps")
    um = "; ".join(f"{n} {100 * res[n][1]['respect_steps']:.1f} % of steps, {100 * res[n][1]['respect_requests']:.1f} "
                   "% of requests" for n in nets)
    return [Figure("fig08", "Constraint respect per net", "96.45 / 91.23 / 82.50 % for LeNet / AlexNet / VGG16",
                   "masked: " + " / ".join(f"{100 * res[n][0]['respect_requests']:.0f} %" for n in nets)
                   + f" of requests (by construction: masks make violations unreachable); unmasked: {um}",
                   "partly", "bundled policy + training (PPO, paper MDP)", [png, f1],
                   "the paper's 'accuracy' is undefined; we give per step and per request (a request counts "
                   "only if all its steps and the formation are legal)",
                   {n: {"masked": res[n][0], "unmasked": res[n][1]} for n in nets})]


def _respect_over_slots(name: str, scenario: Scenario, episodes: int, seed: int) -> dict:
    from planner.registry import make_planner
    from planner.episodes import sample_slot
    from planner.metrics import respect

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

    steps = _steps(ctx, 20_000)
    episodes = _episodes(ctx)
    sc = _scenario(net="lenet", uavs=5, seed=ctx.seed)
    rows, res = [], {}
    for algo in ("ppo", "a2c"):
        served = _respect_over_slots(f"{algo}-raw", sc, episodes, ctx.seed)
        ctx.say(f"training unmasked {algo} on LeNet for {steps} steps")
        run = Run(sc, algo=algo, masked=False, seed=ctx.seed).learn(steps)
        raw = run.check(episodes)
        res[algo] = (served, raw, run.curve)
        rows.append([algo, "bundled, served with masks", served["respect_requests"], served["respect_steps"]])
        rows.append([algo, f"unmasked, {steps} steps", raw["respect_requests"], raw["respect_steps"]])
    f1 = _csv(ctx, "fig17_ppo_a2c.csv", ["algo", "agent", "respect_requests", "respect_steps"], rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(2)
    ax.bar(x - 0.27, [94, 88], 0.27, label="paper", color="lightgray")
    ax.bar(x, [100 * res[a][0]["respect_requests"] for a in ("ppo", "a2c")], 0.27, label="ours, masked")
    ax.bar(x + 0.27, [100 * res[a][1]["respect_steps"] for a in ("ppo", "a2c")], 0.27, label="ours, unmasked (steps)")
    ax.set_xticks(x, ["PPO", "A2C"])
    ax.set_ylabel("constraints respected (%)")
    ax.legend(fontsize=7, loc="lower left")
    png = _save(fig, ctx, "fig17.png", f"LeNet, 5 UAVs, {episodes} fresh slots; unmasked agents trained {steps} steps")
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
    steps = _steps(ctx, 20_000)
    rows, out = [], {}
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for n in sizes:
        run = Run(_scenario(net="lenet", uavs=n, seed=ctx.seed, n_hot_cells=min(2, n)), seed=ctx.seed).learn(steps)
        rows += [[n, t, r] for t, r, _ in run.curve]
        t, m = smooth(run.curve)
        ax.plot(t, m, label=f"{n} UAVs")
        out[n] = trend(run.curve)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.legend(fontsize=8)
    f1 = _csv(ctx, "fig18_uavs.csv", ["uavs", "timestep", "episode_return"], rows)
    png = _save(fig, ctx, "fig18.png", f"masked PPO, LeNet, {steps} steps each, no warm start")
    return [Figure("fig18", "Rewards vs number of UAVs", "more UAVs converge faster",
                   "; ".join(f"{n} UAVs: {a:.2f} -> {b:.2f}" for n, (a, b) in out.items() if a is not None),
                   "n/a", "training (MaskablePPO)", [png, f1],
                   "returns are minus latency, which differs with the swarm, so levels are not comparable "
                   "across sizes; see the curves' shape", {"trend": {str(k): v for k, v in out.items()}})]


def fig19(ctx: Ctx) -> list[Figure]:
    from splitinfer.bench.training_runs import Run, smooth

    steps = _steps(ctx, 15_000)
    sc3 = _scenario(net="lenet", uavs=3, seed=ctx.seed)
    run = Run(sc3, seed=ctx.seed).learn(steps)
    run.switch(dataclasses.replace(sc3, uavs=4), "4 UAVs (one joins)").learn(steps)
    run.switch(sc3, "3 UAVs (one leaves)").learn(steps)
    f1 = _csv(ctx, "fig19_dynamic.csv", ["timestep", "episode_return"], [[t, r] for t, r, _ in run.curve])
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    t, m = smooth(run.curve, 60)
    ax.plot(t, m)
    for at, label in run.phases:
        ax.axvline(at, color="gray", ls=":")
        ax.text(at, ax.get_ylim()[1], label, fontsize=7, va="top")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    png = _save(fig, ctx, "fig19.png", f"one masked PPO policy, LeNet, {steps} steps per phase; the observation "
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


#: cheap first; each entry: (function, figures it makes)
FIGURES = [(fig11, "11"), (fig12, "12"), (fig13, "13"), (fig09_10, "9, 10"), (fig16, "16"), (fig08, "8"),
           (fig17, "17"), (fig04_07, "4-7"), (fig18, "18"), (fig19, "19"), (fig14, "14")]
NOT_DONE = {"fig15": "convergence of the QoS reward term alone (AlexNet, S_f = 1): the environments report the "
                     "whole return per episode, not its hot-cell term; Fig. 14's coverage vs S_f is measured instead",
            "fig14 baselines": "the sigmoid and linear demand baselines of [chang2021multi, liu2020path] are "
                               "not implemented"}


def run_suite(args) -> int:
    from splitinfer.bench.report import command_line, make_run_dir

    quick = bool(args.quick)
    only = {k.strip() for k in (getattr(args, "figures", None) or "").split(",") if k.strip()}
    unknown = only - {fn.__name__ for fn, _ in FIGURES}
    if unknown:
        raise UserError(f"unknown figure {sorted(unknown)[0]!r}; choose from "
                        + ", ".join(fn.__name__ for fn, _ in FIGURES))
    out = make_run_dir(args.out, "paper-quick" if quick else "paper")
    ctx = Ctx(out, quick, args.seed or 0, command_line(),
              log=lambda t: print(f"suite: {t}", file=sys.stderr, flush=True))
    figures, failed = [], {}
    t0 = time.monotonic()
    try:
        for fn, label in FIGURES:
            if only and fn.__name__ not in only:
                continue
            ctx.say(f"{fn.__name__} (Fig. {label})")
            t = time.monotonic()
            try:
                made = fn(ctx)
            except UserError as exc:
                failed[fn.__name__] = str(exc)
                continue
            for f in made:
                f.seconds = time.monotonic() - t
            figures += made
    finally:
        if ctx.swarm is not None:
            startups = ctx.swarm.startups
            ctx.swarm.__exit__(None, None, None)
        else:
            startups = 0
    doc = {"command": ctx.command, "quick": quick, "seconds": time.monotonic() - t0, "swarm_startups": startups,
           "figures": [dataclasses.asdict(f) for f in figures], "failed": failed, "not_done": NOT_DONE}
    (out / "suite.json").write_text(json.dumps(doc, indent=1, default=str) + "\n")
    (out / "REPORT.md").write_text(report_md(figures, doc))
    if getattr(args, "json", False):
        print(json.dumps(doc, indent=1, default=str))
    else:
        for f in figures:
            print(f"{f.key:9} agree: {f.agree:7} {f.ours}")
        print(f"report: {out / 'REPORT.md'}")
    return 0 if not failed else 1


def report_md(figures: list[Figure], doc: dict) -> str:
    import platform

    lines = ["# The paper's evaluation, redone with splitinfer", "",
             f"Generated by `{doc['command']}` on {platform.node()} ({platform.machine()}, "
             f"{_cores()} cores) at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, in "
             f"{doc['seconds'] / 60:.1f} minutes{' (--quick: small runs)' if doc['quick'] else ''}. "
             "The machine was shared with other jobs, so wall-clock figures are noisy. Every number below "
             "comes from a run of this command; the real-runtime figures used one LeNet swarm, started "
             f"{doc['swarm_startups']} time(s).", "",
             "| figure | paper | ours | agree | from |", "|---|---|---|---|---|"]
    for f in figures:
        lines.append(f"| {f.key} | {f.paper} | {f.ours} | {f.agree} | {f.backend} |")
    lines.append("")
    for f in figures:
        lines += [f"## {f.key}: {f.title}", "", f"- paper: {f.paper}", f"- ours: {f.ours}", f"- agree: {f.agree}",
                  f"- from: {f.backend}; command: `{doc['command']}`"]
        if f.notes:
            lines.append(f"- note: {f.notes}")
        lines.append("- files: " + ", ".join(f"[{x}]({x})" for x in f.files))
        lines += ["", *[f"![{f.key}]({x})" for x in f.files if x.endswith(".png")], ""]
    lines += ["## Not done", ""]
    lines += [f"- {k}: {v}" for k, v in doc["not_done"].items()]
    lines += [f"- {k}: failed: {v}" for k, v in doc["failed"].items()]
    return "\n".join(lines) + "\n"


def _cores() -> int:
    import os

    return os.cpu_count() or 0


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:+.1f} %"
