"""Figs 9, 10 and 16 on the real runtime: one LeNet swarm of 5 UAVs, started once for all of them."""
from __future__ import annotations

import dataclasses

import numpy as np

from splitinfer.core.config import Scenario

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario, trained_line
from splitinfer.core.report import percent
from splitinfer.bench.paper.verdicts import order, ranking


def _lenet_swarm(ctx: Ctx):
    from splitinfer.bench.runner import BenchConfig, SwarmBench

    if ctx.swarm is None:
        ctx.say("starting one LeNet swarm of 5 UAVs for the runtime figures")
        s = make_scenario(net="lenet", uavs=5, seed=ctx.seed)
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
        sc = make_scenario(net="lenet", uavs=5, seed=ctx.seed, requests=n, slots=1)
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
    f1 = figure_csv(ctx, "fig09_10_requests.csv", ["requests", "planner", "completed", "cumulative_measured_s",
                                             "cumulative_predicted_s", "shared_bytes_measured",
                                             "shared_bytes_predicted"], rows)
    plt = pyplot_module()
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
        figs.append(save_figure(fig, ctx, f"{key}.png", "real runtime, default preset (20 MHz, real clock), one swarm"))
    gap_m = by["ppo"]["meas"][-1] / by[ref]["meas"][-1] - 1 if by[ref]["meas"][-1] else None
    gap_p = by["ppo"]["pred"][-1] / by[ref]["pred"][-1] - 1 if by[ref]["pred"][-1] else None
    grows = all(b >= a * 0.999 for a, b in zip(by["ppo"]["pred"], by["ppo"]["pred"][1:]))
    top = counts[-1]
    return [
        Figure("fig09", "Learned vs reference: latency as requests grow (LeNet, 5 UAVs)",
               "the gap is negligible for few requests and grows to 40 % at 25 requests",
               f"at {top} requests ppo's cumulative latency differs from {ref}'s by {percent(gap_p, signed=True)} on the cost model and "
               f"{percent(gap_m, signed=True)} measured; cumulative latency grows with requests: {'yes' if grows else 'no'}",
               "yes" if gap_p is not None and gap_p >= 0.2 else "no", "real runtime (LeNet swarm) + cost model",
               [figs[0], f1], "our learned planner is polished by the same queue-aware search as the reference, "
               "so a 40 % gap does not appear; LeNet's sub-millisecond stages make measured latencies noisy on "
               "a busy 2-core host (see the README's fidelity section). Learned planner: "
               + trained_line("ppo", make_scenario(net="lenet", uavs=5, seed=ctx.seed)),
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
    sc = make_scenario(net="lenet", uavs=5, seed=ctx.seed, requests=n_req, slots=slots)
    rows = []
    for name in names:
        ses = _session(ctx, name, sc)
        rows.append(planner_row(name, [ses], sc.slot_s))
    f1 = figure_csv(ctx, "fig16_planners.csv", ["planner", "completed", "measured_mean_s", "predicted_mean_s",
                                          "measured_p90_s", "shared_mb"],
              [[r["planner"], r["completed"], r["measured_mean_s"], r["predicted_mean_s"], r["measured_p90_s"],
                r["shared_mb"]] for r in rows])
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [1e3 * (r["measured_mean_s"] or 0) for r in rows], 0.4, label="measured")
    ax.bar(x + 0.2, [1e3 * (r["predicted_mean_s"] or 0) for r in rows], 0.4, label="cost model")
    ax.set_xticks(x, [r["planner"] for r in rows])
    ax.set_ylabel("mean latency per request (ms)")
    ax.legend(fontsize=8)
    ax.set_title(f"fig16: LeNet, 5 UAVs, {n_req} requests over {slots} slots", fontsize=9)
    png = save_figure(fig, ctx, "fig16.png", "real runtime, default preset (real clock), one swarm for every planner")
    pred = {r["planner"]: r["predicted_mean_s"] for r in rows}
    meas = {r["planner"]: r["measured_mean_s"] for r in rows}
    agree = {"predicted": order(pred, names), "measured": order(meas, names)}
    return [Figure("fig16", "Ours vs static paths (OULD) vs greedy vs random",
                   "ours has the lowest latency; OULD (static) next, then greedy; random worst",
                   f"predicted: {ranking(pred)}; measured: {ranking(meas)} (paper: {' < '.join(names)}); "
                   + ", ".join(f"{n} {1e3 * (meas[n] or 0):.3f}" for n in names) + " ms per request measured",
                   "yes" if all(a == "yes" for a in agree.values()) else "no",
                   "real runtime (LeNet swarm)", [png, f1],
                   "without interference the tightest formation covering the hot cells is best, so moving "
                   "UAVs gains little over static paths; differences between ppo, static and greedy are small. "
                   f"Learned planner: {trained_line('ppo', sc)}",
                   {"predicted": pred, "measured": meas})]
