"""``splitinfer plan``: every planner over the same seeded runs, scored on the cost model."""
from __future__ import annotations

import argparse
import json

from planner.budgets import MILP_NODES, SEARCH_MOVES
from splitinfer.cli.options import add_scenario_options, writable_path

ALL = ["ppo", "ppo-raw", "a2c", "a2c-raw", "greedy", "random", "static", "optimal"]
LEARNED = {"ppo": "ppo", "ppo-raw": "ppo", "a2c": "a2c", "a2c-raw": "a2c"}  # planner -> policy algo


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_options(parser, net_default="lenet")
    p = parser.add_argument_group("evaluation")
    p.add_argument("--planners", default=None,
                   help=f"comma-separated subset of {','.join(ALL)} (default: all that are available)")
    p.add_argument("--runs", type=int, default=10, help="seeded runs (seeds SEED..SEED+RUNS-1)")
    p.add_argument("--policy", metavar="RUN_DIR|FILE.npz", help="policy for ppo (default: the bundled one)")
    p.add_argument("--a2c-policy", metavar="RUN_DIR|FILE.npz", help="policy for a2c (default: the bundled one)")
    p.add_argument("--search-moves", type=int, default=SEARCH_MOVES,
                   help="queue-aware local search budget per search, in evaluated moves, for every planner that searches")
    p.add_argument("--milp-nodes", type=int, default=MILP_NODES,
                   help="branch-and-bound nodes per MILP solve for optimal/static")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="safety time limit per MILP solve, seconds (a result that hits it depends on the machine)")
    p.add_argument("--out", metavar="FILE.json", help="also write the results here")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    import sys

    from splitinfer.cli.options import scenario_from_args
    from splitinfer.errors import UserError

    from planner.evaluation import evaluate_planners
    from planner.policy_io import find_bundled

    scenario = scenario_from_args(args)
    writable_path(args.out)
    if args.runs < 1:
        raise UserError("--runs must be >= 1")
    if args.planners:
        names = [n.strip() for n in args.planners.split(",") if n.strip()]
        bad = [n for n in names if n not in ALL]
        if bad:
            raise UserError(f"unknown planner {bad[0]!r}; choose from {', '.join(ALL)}")
    else:
        given = {"ppo": args.policy, "a2c": args.a2c_policy}
        names = [n for n in ALL if n not in LEARNED or given[LEARNED[n]] or find_bundled(LEARNED[n], scenario)]
    if args.search_moves < 0 or args.milp_nodes < 1:
        raise UserError("--search-moves must be >= 0 and --milp-nodes >= 1")
    exact_kw = {"time_limit_s": args.time_limit, "node_limit": args.milp_nodes, "search_moves": args.search_moves}
    kwargs = {"optimal": dict(exact_kw), "static": dict(exact_kw)}
    for name, algo in LEARNED.items():
        kw = {}
        if algo == "ppo" and args.policy:
            kw["policy"] = args.policy
        if algo == "a2c" and args.a2c_policy:
            kw["policy"] = args.a2c_policy
        if not name.endswith("-raw"):
            kw["polish_moves"] = args.search_moves
        kwargs[name] = kw
    seeds = list(range(scenario.seed, scenario.seed + args.runs))

    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("planning", total=len(names) * len(seeds))
        results = evaluate_planners(scenario, names, seeds, progress=lambda n, s: bar.advance(task),
                                    planner_kwargs=kwargs)
    doc = {"scenario": scenario.to_json(), "seeds": seeds, "results": results,
           "command": "splitinfer " + " ".join(sys.argv[1:])}
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(json.dumps(doc, indent=2))
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    from splitinfer.report import print_table

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f} %"

    rows = [[r["planner"], str(r["requests"]), f"{r['mean_s']:.4g}", f"{r['p95_s']:.4g}",
             f"{r['isolated_mean_s']:.4g}", pct(r["gap_to_optimal"]), pct(r["respect_steps"]),
             pct(r["respect_requests"]), pct(r["hot_coverage"]), f"{r['shared_bytes_per_request']:.0f}",
             f"{r['decision_ms_per_slot']:.3g}", f"{r['decision_ms_per_layer']:.3g}",
             "-" if r["polish_ms_per_slot"] is None else f"{r['polish_ms_per_slot']:.3g}"] for r in results]
    print_table(f"{scenario.net}, {scenario.uavs} UAVs, {len(seeds)} runs x {scenario.slots} slots (queued latency, s)",
                ["planner", "requests", "mean", "p95", "isolated", "gap to optimal", "steps ok", "requests ok",
                 "hot covered", "shared B/req", "ms/slot", "ms/layer", "polish ms/slot"], rows)
    return 0
