"""Planner cost benchmark: decision time of every planner, and the reference's solve, as the slot grows.

One slot of the default preset (seeded workload, all requests in the slot) is planned by each
planner while one dimension grows from a base of 5 UAVs, 25 cells, 8 requests: UAVs (5 to 50,
on 100 cells), cells (25 to 100) and requests per slot (2 to 32). Every planner of the registry
runs: each heuristic beside its ``+search`` twin (the shared queue-aware search,
``planner.solvers.budgets.SEARCH_MOVES`` evaluated moves), the learned ones where a policy fits,
``search`` and the reference ``best-known`` (proven optimal by enumeration where the slot is small
enough, else the best known plan with a MILP lower bound: "best known"). Per point it reports the median ``plan()`` time over
``--repeats`` calls; for the reference's MILP bound alone its solve time, its branch-and-bound
nodes and whether HiGHS proved it or stopped at its node limit (``planner.solvers.budgets.MILP_NODES``;
a 60 s time limit is only a safety net); and the cost of one evaluated move on this host (one
FIFO-queued score of the slot, what every search budget counts). Writes a figure
(``benchmarks/figures/planner_cost_<net>.png``) and the ``planner_cost_<net>`` section of RESULTS.md.

    python -m benchmarks.planner_cost                     # LeNet, about 8 minutes here
    python -m benchmarks.planner_cost --net alexnet --planners greedy,best-known
    python -m benchmarks.planner_cost --rows rows.jsonl   # render the rows an earlier run printed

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

BASE = {"uavs": 5, "cells": 25, "requests": 8}
SWEEPS = {"uavs": [5, 10, 20, 50], "cells": [25, 49, 100], "requests": [2, 4, 8, 16, 32]}
PLANNERS = ["greedy", "greedy+search", "random", "random+search", "static", "static+search", "ppo-raw", "ppo",
            "imitation-raw", "imitation", "search", "best-known"]
REFERENCE = "best-known"
BOUND = "reference MILP bound"


def state_for(net: str, uavs: int, cells: int, requests: int, seed: int):
    import math

    from splitinfer.core.config import DEVICE_KINDS, resolve_scenario
    from splitinfer.core.costs import net_profile
    from splitinfer.core.plan import SwarmState, UavState
    from splitinfer.core.workload import make_workload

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
    from planner.planners.registry import make_planner
    from planner.policy.files import served_history
    from splitinfer.core.errors import UserError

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
            "status": info.get("status"), "gap": info.get("gap"),
            "policy": served_history(planner)}  # a learned planner's policy file and what trained it


#: the reference MILP's safety net (seconds); its budget is MILP_NODES
MILP_TIME_LIMIT_S = 60.0


def reference_solve(state) -> dict:
    from planner.solvers.budgets import MILP_NODES
    from planner.solvers.milp import best_rate_fn, solve_placement

    t0 = time.perf_counter()
    res = solve_placement(state, state.positions(), time_limit_s=MILP_TIME_LIMIT_S, node_limit=MILP_NODES,
                          rate=best_rate_fn(state))
    seconds = time.perf_counter() - t0
    limit = None
    if res.status == "time_limit":
        limit = "time" if seconds >= MILP_TIME_LIMIT_S * 0.99 else "nodes"
    return {"solve_s": seconds, "milp_status": res.status, "nodes": res.nodes, "limit": limit,
            "node_limit": MILP_NODES, "gap": res.gap if res.routes is not None else None}


def move_cost(state, repeats: int = 20) -> float:
    """Seconds one evaluated move costs here: a FIFO-queued score of the whole slot
    (:class:`planner.solvers.scoring.QueuedScorer`), what the searches' budgets count."""
    from planner.planners.greedy import GreedyPlanner
    from planner.solvers.scoring import QueuedScorer

    plan = GreedyPlanner(state.scenario).plan(state)
    scorer = QueuedScorer(state, plan.positions)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        scorer.total(plan.routes)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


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
                slow_one = name in ("best-known", "search") or name.endswith("+search") or name == "ppo"
                r = time_planner(name, scenario, state, 1 if slow_one else repeats)
                rows.append({**point, **r})
                if r.get("median_s", 0) > budget_s:
                    slow.add(name)
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            ref = reference_solve(state)
            rows.append({**point, "planner": BOUND, "median_s": ref["solve_s"], "status": ref["milp_status"],
                         **{k: ref[k] for k in ("nodes", "limit", "node_limit", "gap")}})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            rows.append({**point, "planner": "one move", "median_s": move_cost(state)})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def figure(rows: list[dict], path: Path, net: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    for ax, dim in zip(axes, SWEEPS):
        ax.set_prop_cycle(color=plt.cm.tab20.colors)  # a colour per planner (there are more than ten)
        names = list(dict.fromkeys(r["planner"] for r in rows if r["sweep"] == dim))
        for name in names:
            pts = [(r[dim], r["median_s"]) for r in rows if r["sweep"] == dim and r["planner"] == name and
                   "median_s" in r]
            if pts:
                style = {BOUND: ":", "one move": "--"}.get(name, "-")
                ax.plot(*zip(*pts), marker="o", markersize=3, linestyle=style, label=name)
        ax.set_xlabel({"uavs": "UAVs (100 cells)", "cells": "cells (5 UAVs)", "requests": "requests in the slot"}[dim])
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("decision time per slot (s)")
    full = max(axes, key=lambda a: len(a.get_lines()))  # the legend where the most planners were drawn
    if full.get_lines():
        full.legend(fontsize=6, ncol=2)
    fig.suptitle(f"planner cost vs size, {net} (median; budgets in moves and nodes)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _fmt_s(t: float) -> str:
    return f"{t * 1e3:.2f} ms" if t < 0.01 else f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.1f} s"


def _nodes(n) -> str:
    return "? nodes" if n is None else f"{n} node{'s' if n != 1 else ''}"


def markdown(rows: list[dict], net: str, fig_rel: str, load: str) -> str:
    from benchmarks._results import table

    from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES

    planners = [p for p in dict.fromkeys(r["planner"] for r in rows) if p not in (BOUND, "one move")]
    points = list(dict.fromkeys((r["sweep"], r["uavs"], r["cells"], r["requests"]) for r in rows))
    key = lambda r: (r["sweep"], r["uavs"], r["cells"], r["requests"])  # noqa: E731
    body = []
    for p in points:
        cells = []
        at = {r["planner"]: r for r in rows if key(r) == p}
        for name in planners:
            r = at.get(name)
            if r is None or "median_s" not in r:
                cells.append("-" if r is None or r.get("skipped", "").startswith("over") else "n/a")
                continue
            text = _fmt_s(r["median_s"])
            if name == REFERENCE and r.get("status"):
                text += f" ({r['status']})"
            cells.append(text)
        b = at.get(BOUND)
        cells.append("-" if b is None else f"{_fmt_s(b['median_s'])}, {_nodes(b.get('nodes'))}" +
                     (f" (**{b['limit']} limit**)" if b.get("limit") else " (proven)" if b.get("status") == "optimal"
                      else f" ({b.get('status')})"))
        m = at.get("one move")
        cells.append("-" if m is None else _fmt_s(m["median_s"]))
        n = next((r["requests_in_slot"] for r in at.values() if "requests_in_slot" in r), p[3])
        body.append([p[0], p[1], p[2], n, *cells])
    text = (f"Decision time per slot, {net}, default preset, one seeded slot per point; base 5 UAVs / 25 cells / "
            "8 requests, one dimension grown at a time (the UAV sweep on 100 cells; \"requests\" is what the "
            "seeded slot holds). Every planner of the registry; `best-known` is the reference (proven optimal by "
            "enumeration where small, else the best known plan with a MILP lower bound: \"best known\"); \"reference MILP bound\" "
            f"is that bound's HiGHS solve alone, with its branch-and-bound nodes (limit {MILP_NODES}; "
            f"{MILP_TIME_LIMIT_S:.0f} s is only a safety net). \"one move\": one FIFO-queued score of the slot "
            "(`planner.solvers.scoring.QueuedScorer.total`), the unit of every search budget.\n\n"
            f"What the times mean: every search is budgeted in work, not seconds ({SEARCH_MOVES} evaluated moves "
            f"per search, {MILP_NODES} MILP nodes per solve), so each planner's plan at a point is the same on any "
            "machine and at any load; only the time it takes is the host's (the stamp's): one Python thread "
            f"({load}). A `+search` twin costs its planner's time plus up to {SEARCH_MOVES} moves "
            "(fewer when the search converges) at the \"one move\" price, so on a k-times faster core every time "
            "here shrinks about k-fold; medians, one call for the searching planners, "
            "`--repeats` for the others.\n\n")
    text += table(["sweep", "UAVs", "cells", "requests", *planners, BOUND, "one move"], body)
    text += "\n" + within_slot(rows, net) + "\n\n" + reference_limits(rows) + "\n"
    skipped = sorted({f"{r['planner']}: {r['skipped']}" for r in rows if "skipped" in r and
                      not r["skipped"].startswith("over")})
    text += policy_notes(rows)
    if skipped:
        text += "\nNot run: " + "; ".join(skipped) + ".\n"
    text += ("\n\"-\": not measured (the planner took over the run's budget at a smaller size of that sweep, or the "
             "run ended first).\n")
    text += f"\n![planner cost]({fig_rel})\n"
    return text


def policy_notes(rows: list[dict]) -> str:
    """The policy file each learned planner served and what trained it (the name alone does not
    say), per planner and file, with the swarm sizes it served."""
    from benchmarks import _results

    served: dict[tuple[str, str], tuple[dict, set]] = {}
    for r in rows:
        if r.get("policy"):
            served.setdefault((r["planner"], r["policy"]["file"]), (r["policy"], set()))[1].add(r["uavs"])
    lines = _results.policy_notes({f"{name} (at {', '.join(map(str, sorted(uavs)))} UAVs)": h
                                   for (name, _), (h, uavs) in served.items()})
    return "\n".join(lines) + "\n" if lines else ""


def within_slot(rows: list[dict], net: str) -> str:
    """Which planners decide within one slot of the net's default length at the largest swarm measured."""
    from splitinfer.core.config import NET_SLOT_S

    slot = NET_SLOT_S[net]
    timed = [r for r in rows if r["sweep"] == "uavs" and "median_s" in r and r["planner"] not in (BOUND, "one move")]
    if not timed:
        return f"The {net} slot is {_fmt_s(slot)} long; the UAV sweep was not measured."
    n = max(r["uavs"] for r in timed)
    at = sorted((r for r in timed if r["uavs"] == n), key=lambda r: r["median_s"])
    fit = [f"`{r['planner']}`" for r in at if r["median_s"] <= slot]
    over = [f"`{r['planner']}` ({r['median_s'] / slot:.1f}x)" for r in at if r["median_s"] > slot]
    return (f"Within the slot: the {net} slot is {_fmt_s(slot)} long; at {n} UAVs "
            + (f"{', '.join(fit)} decide{'s' if len(fit) == 1 else ''} within it" if fit else "no planner decides within it")
            + (f", and these take longer, in slots: {', '.join(over)}" if over else "") + ".")


def reference_limits(rows: list[dict]) -> str:
    """Per sweep: the first size where the reference could not enumerate (best known), and the first
    where its MILP bound stopped at its node (or time) limit instead of being proven."""
    out = []
    for dim in SWEEPS:
        ex = [r for r in rows if r["sweep"] == dim and r["planner"] == REFERENCE and "median_s" in r]
        bd = [r for r in rows if r["sweep"] == dim and r["planner"] == BOUND]
        bounded = next((r for r in ex if r.get("status") == "best known"), None)
        limited = next((r for r in bd if r.get("limit")), None)
        size = lambda r: f"{r[dim]} {dim}"  # noqa: E731
        part = f"{dim} sweep: `best-known` "
        part += (f"enumerates up to {size(ex[-1])}" if ex and bounded is None else
                 f"needs its MILP bound from {size(bounded)} on" if bounded else "not measured")
        part += "; the MILP bound " + (f"first stops at its {limited['limit']} limit at {size(limited)} "
                                        f"({_nodes(limited['nodes'])}, {_fmt_s(limited['median_s'])})" if limited else
                                        f"is proven within its limit at every size measured (largest {size(bd[-1])}: "
                                        f"{_nodes(bd[-1].get('nodes'))}, {_fmt_s(bd[-1]['median_s'])})" if bd else
                                        "was not solved")
        out.append(f"- {part}.")
    return "The reference's limits:\n\n" + "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--net", default="lenet")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget", type=float, default=20.0, help="stop growing a planner past this many seconds")
    ap.add_argument("--max-requests", type=int, default=max(SWEEPS["requests"]),
                    help="largest requests-per-slot point of the requests sweep")
    ap.add_argument("--sweeps", default=",".join(SWEEPS), help="which dimensions to grow")
    ap.add_argument("--rows", type=Path, help="render from rows an earlier run printed (JSON lines) instead of running")
    ap.add_argument("--out", type=Path, help="write the rows as JSON")
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from benchmarks._results import load_average, update_section

    SWEEPS["requests"] = [r for r in SWEEPS["requests"] if r <= args.max_requests]
    for dim in [d for d in SWEEPS if d not in args.sweeps.split(",")]:
        del SWEEPS[dim]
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
            command = (f"python -m benchmarks.planner_cost --net {args.net} --budget {args.budget:g} --repeats "
                       f"{args.repeats} (the rows it printed, rendered with --rows)")
        update_section(f"planner_cost_{args.net}", markdown(rows, args.net, f"figures/{fig.name}", load_average()),
                       command=command)
    print(f"figure: {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
