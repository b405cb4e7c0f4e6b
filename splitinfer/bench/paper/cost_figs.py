"""Figs 11-13 from planner runs scored on the shared cost model (no swarm)."""
from __future__ import annotations

import dataclasses

import numpy as np

from splitinfer.core.config import DeviceKind, Scenario
from splitinfer.core.errors import UserError

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario
from splitinfer.bench.paper.verdicts import trend


def _plan_runs(planner_name: str, scenario: Scenario, kinds: list[DeviceKind] | None = None):
    """Slots of the seeded workload planned by ``planner_name`` and scored (custom kinds allowed)."""
    from planner.planners.registry import make_planner
    from splitinfer.core.costs import net_profile
    from splitinfer.core.plan import SwarmState, UavState, evaluate
    from splitinfer.core.workload import make_workload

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
                    sc = make_scenario(net="alexnet", uavs=5, devices=kind, requests=n, slots=5, seed=sd)
                    runs = _plan_runs(name, sc)
                    vals.append(sum(rc.predicted_s for _, _, cost in runs for rc in cost.requests.values()))
                tot[(kind, n, name)] = float(np.mean(vals))
                rows.append([kind, n, name, tot[(kind, n, name)], tot[(kind, n, name)] / n])
    f1 = figure_csv(ctx, "fig11_devices.csv", ["device", "requests", "planner", "total_latency_s", "per_request_s"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(2)
    for k, kind in enumerate(("rpi-560", "rpi-512", "rpi-256")):
        ax.bar(x + (k - 1) * 0.25, [tot[(kind, n, names[0])] for n in (10, 20)], 0.25, label=f"e = {kind[4:]}e6")
    ax.set_xticks(x, ["10 requests", "20 requests"])
    ax.set_ylabel("total latency of the batch (s)")
    ax.legend(fontsize=8)
    ax.set_title(f"fig11: AlexNet, 5 identical UAVs, planner {names[0]}", fontsize=9)
    png = save_figure(fig, ctx, "fig11.png", "cost model (FIFO-queued latency), default preset (20 MHz)")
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
    rows, shared, feasible = [], {m: [] for m in modes}, {m: [] for m in modes}
    base = make_scenario(net="alexnet", uavs=5, seed=ctx.seed, requests=12, slots=3)
    for mode in modes:
        for mib in budgets:
            sc = dataclasses.replace(base, memory_mode=mode)
            kinds = [DeviceKind(k.name, k.mults_per_s, mib << 20) for k in sc.device_kinds()]
            runs = _plan_runs("greedy", sc, kinds)
            b = sum(c.total_shared_bytes for _, _, c in runs)
            ok = all(c.feasible for _, _, c in runs)
            shared[mode].append(b)
            feasible[mode].append(ok)
            rows.append([mode, mib, b, ok])
    f1 = figure_csv(ctx, "fig12_memory.csv", ["memory_mode", "budget_mib", "shared_bytes", "feasible"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for mode in modes:
        ax.plot(budgets, np.array(shared[mode]) / 1e6, "-o", ms=3, label={"resident": "weights loaded once per UAV",
                                                                          "per_request": "eq. 8a literally (per request)"}[mode])
    ax.set_xlabel("weight memory per UAV (MiB)")
    ax.set_ylabel("shared data, 12 requests (MB)")
    ax.legend(fontsize=8)
    ax.set_title("fig12: AlexNet, 5 UAVs, planner greedy", fontsize=9)
    png = save_figure(fig, ctx, "fig12.png", "cost model (planner runs), default preset")
    agree = {m: trend(shared[m], feasible[m]) for m in modes}

    def feasible_points(m):
        pts = [f"{b / 1e6:.2f} MB at {mib}" for mib, b, ok in zip(budgets, shared[m], feasible[m]) if ok]
        return ", ".join(pts) + f" MiB ({sum(feasible[m])} of {len(budgets)} budgets feasible)"
    return [Figure("fig12", "Shared data vs memory capacity (AlexNet)",
                   "more memory, less shared data",
                   f"weights once per UAV: {feasible_points('resident')}, falling at every feasible step: "
                   f"{agree['resident']}; eq. 8a literal: {feasible_points('per_request')}, falling: "
                   f"{agree['per_request']}",
                   "yes" if all(a == "yes" for a in agree.values()) else "no", "cost model (planner runs)", [png, f1],
                   "agree checks every feasible point, not the end points: shared data must never rise as memory "
                   "grows. Once a UAV can hold the whole net (244 MB of weights) memory stops forcing splits; the "
                   "compute cap per slot and latency still do, so the greedy plan may split more at a larger budget",
                   {"budgets": budgets, "shared": shared, "feasible": feasible, "agree": agree})]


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
                    sc = make_scenario(net="lenet", uavs=n, seed=ctx.seed, requests=5, slots=1, n_hot_cells=hot,
                                   **{"grid.rows": rows_, "grid.cols": cols})
                except UserError:
                    continue  # fewer UAVs than hot cells: the scenario itself is refused
                runs = _plan_runs("greedy", sc)
                if all(c.feasible for _, _, c in runs):
                    found = n
                    break
            mins[rule].append(found)
            rows.append([cells, rule, hot, found])
    f1 = figure_csv(ctx, "fig13_min_uavs.csv", ["cells", "hot_cells_rule", "hot_cells", "min_uavs"], rows)
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    xs = [r * c for r, c in grids]
    ax.plot(xs, mins["fixed"], "-o", label="2 hot cells")
    ax.plot(xs, mins["scaled"], "-s", label="one hot cell per 10 cells")
    ax.set_xlabel("cells in the grid")
    ax.set_ylabel("fewest UAVs respecting every constraint")
    ax.legend(fontsize=8)
    ax.set_title("fig13: LeNet, 5 requests, planner greedy", fontsize=9)
    png = save_figure(fig, ctx, "fig13.png", "cost model (planner runs), default preset")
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
