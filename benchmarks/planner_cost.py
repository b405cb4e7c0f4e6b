"""Planner cost benchmark: decision time of every planner, and the reference's solve, as the slot grows.

One slot of the default preset (seeded workload, all requests in the slot) is planned by each
planner while one dimension grows from a base of 5 UAVs, 25 cells, 8 requests: UAVs (5 to 50,
on 100 cells), cells (25 to 100) and requests per slot (2 to 32). Per point it reports the
median ``plan()`` time over ``--repeats`` calls and, for the reference, the MILP bound's solve
time and whether HiGHS proved it or stopped at its branch-and-bound node limit
(``planner.budgets.MILP_NODES``; the reference's "time limit" is that count, so the result is
the same on any machine). Writes a figure (``benchmarks/figures/planner_cost.png``) and the
``planner_cost`` section of RESULTS.md.

    python benchmarks/planner_cost.py                     # LeNet, about 5 minutes here
    python benchmarks/planner_cost.py --net alexnet --planners greedy,exact

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

BASE = {"uavs": 5, "cells": 25, "requests": 8}
SWEEPS = {"uavs": [5, 10, 20, 50], "cells": [25, 49, 100], "requests": [2, 4, 8, 16, 32]}
PLANNERS = ["greedy", "random", "static", "search", "exact", "ppo"]


def state_for(net: str, uavs: int, cells: int, requests: int, seed: int):
    import math

    from splitinfer.config import DEVICE_KINDS, resolve_scenario
    from splitinfer.costs import net_profile
    from splitinfer.plan import SwarmState, UavState
    from splitinfer.workload import make_workload

    side = int(math.isqrt(cells))
    scenario = resolve_scenario("default", overrides={"net": net, "uavs": uavs, "requests": requests, "slots": 1,
                                                      "seed": seed, "grid.rows": side, "grid.cols": side})
    w = make_workload(scenario, 16)
    kinds = scenario.device_kinds()
    state = SwarmState(scenario, net_profile(net), 0,
                       tuple(UavState(u, DEVICE_KINDS[kinds[u].name], w.start_cells[u]) for u in range(uavs)),
                       tuple(w.hot_cells), w.slot_requests(0))
    return scenario, state


def time_planner(name: str, scenario, state, repeats: int) -> dict:
    from planner.base import make_planner
    from splitinfer.errors import UserError

    try:
        planner = make_planner(name, scenario)
    except UserError as exc:
        return {"planner": name, "skipped": str(exc).split(";")[0]}
    times, info = [], {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan = planner.plan(state)
        times.append(time.perf_counter() - t0)
        info = dict(plan.info or {})
    return {"planner": name, "median_s": statistics.median(times), "runs": len(times),
            "status": info.get("status"), "gap": info.get("gap")}


def reference_solve(state) -> dict:
    from planner.budgets import MILP_NODES
    from planner.exact import best_rate_fn, solve_placement

    t0 = time.perf_counter()
    res = solve_placement(state, state.positions(), time_limit_s=60.0, node_limit=MILP_NODES, rate=best_rate_fn(state))
    return {"solve_s": time.perf_counter() - t0, "milp_status": res.status}


def sweep(net: str, planners: list[str], repeats: int, seed: int, budget_s: float) -> list[dict]:
    rows = []
    slow: set[str] = set()  # planners that took over budget_s at a smaller size of this sweep
    for dim, values in SWEEPS.items():
        slow.clear()
        for v in values:
            size = dict(BASE, **{dim: v})
            if dim == "uavs" and v > 5:
                size["cells"] = 100
            scenario, state = state_for(net, size["uavs"], size["cells"], size["requests"], seed)
            point = {"sweep": dim, **size, "requests_in_slot": len(state.requests)}
            for name in planners:
                if name in slow:
                    rows.append({**point, "planner": name, "skipped": f"over {budget_s:.0f} s at a smaller size"})
                    print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
                    continue
                r = time_planner(name, scenario, state, 1 if name in ("exact", "search") else repeats)
                rows.append({**point, **r})
                if r.get("median_s", 0) > budget_s:
                    slow.add(name)
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            ref = reference_solve(state)
            rows.append({**point, "planner": "reference MILP bound", "median_s": ref["solve_s"],
                         "status": ref["milp_status"]})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def figure(rows: list[dict], path: Path, net: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    for ax, dim in zip(axes, SWEEPS):
        names = list(dict.fromkeys(r["planner"] for r in rows if r["sweep"] == dim))
        for name in names:
            pts = [(r[dim], r["median_s"]) for r in rows if r["sweep"] == dim and r["planner"] == name and
                   "median_s" in r]
            if pts:
                ax.plot(*zip(*pts), marker="o", label=name)
        ax.set_xlabel({"uavs": "UAVs (100 cells)", "cells": "cells (5 UAVs)", "requests": "requests in the slot"}[dim])
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("decision time per slot (s)")
    axes[-1].legend(fontsize=7)
    fig.suptitle(f"planner cost vs size, {net} (median; shared 2-core machine)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def markdown(rows: list[dict], net: str, fig_rel: str, load: str) -> str:
    from _results import table

    planners = list(dict.fromkeys(r["planner"] for r in rows))
    points = list(dict.fromkeys((r["sweep"], r["uavs"], r["cells"], r["requests"]) for r in rows))
    body = []
    for p in points:
        cells = []
        for name in planners:
            r = next((r for r in rows if (r["sweep"], r["uavs"], r["cells"], r["requests"]) == p and
                      r["planner"] == name), None)
            if r is None or "median_s" not in r:
                cells.append("-" if r is None else "n/a")
                continue
            t = r["median_s"]
            text = f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.1f} s"
            if r.get("status") in ("bounded", "time_limit"):
                text += f" ({r['status']})"
            cells.append(text)
        body.append([p[0], p[1], p[2], p[3], *cells])
    limited = [r for r in rows if r["planner"] == "reference MILP bound" and r.get("status") == "time_limit"]
    first = min(limited, key=lambda r: (r["uavs"], r["cells"], r["requests"])) if limited else None
    skipped = sorted({f"{r['planner']}: {r['skipped']}" for r in rows if "skipped" in r})
    text = (f"Decision time per slot, {net}, default preset, one seeded slot per point; base 5 UAVs / 25 cells / "
            "8 requests, one dimension grown at a time (the UAV sweep on 100 cells). `exact` is the reference "
            "planner (exact by enumeration where small, else the best known plan with a MILP bound: "
            "\"bounded\"); \"reference MILP bound\" is that bound's HiGHS solve alone (\"time_limit\": it stopped at "
            f"its node limit). Shared machine ({load}): medians, compare within a row.\n\n")
    text += table(["sweep", "UAVs", "cells", "requests", *planners], body)
    text += ("\nThe reference first needs its limit at " +
             (f"{first['uavs']} UAVs, {first['cells']} cells, {first['requests']} requests."
              if first else "no size measured here (every MILP bound was proven).") + "\n")
    if skipped:
        text += "\nNot run: " + "; ".join(skipped) + ".\n"
    text += ("\n\"-\": not measured (the planner took over the run's budget at a smaller size of that sweep, or the "
             "run ended first).\n")
    text += f"\n![planner cost]({fig_rel})\n"
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--net", default="lenet")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget", type=float, default=60.0, help="stop growing a planner past this many seconds")
    ap.add_argument("--max-requests", type=int, default=max(SWEEPS["requests"]),
                    help="largest requests-per-slot point of the requests sweep")
    ap.add_argument("--rows", type=Path, help="render from rows an earlier run printed (JSON lines) instead of running")
    ap.add_argument("--out", type=Path, help="write the rows as JSON")
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from _results import load_average, update_section

    SWEEPS["requests"] = [r for r in SWEEPS["requests"] if r <= args.max_requests]
    if args.rows:
        rows = [json.loads(line) for line in args.rows.read_text().splitlines() if line.startswith("{")]
    else:
        rows = sweep(args.net, args.planners.split(","), args.repeats, args.seed, args.budget)
    fig = HERE / "figures" / f"planner_cost_{args.net}.png"
    figure(rows, fig, args.net)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    if not args.no_results:
        command = None
        if args.rows:
            command = (f"python benchmarks/planner_cost.py --net {args.net} --budget {args.budget:g} --repeats "
                       f"{args.repeats} (the rows it printed, rendered with --rows)")
        update_section(f"planner_cost_{args.net}", markdown(rows, args.net, f"figures/{fig.name}", load_average()),
                       command=command)
    print(f"figure: {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
