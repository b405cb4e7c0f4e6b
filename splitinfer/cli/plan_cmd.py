"""``splitinfer plan``: every planner over the same seeded runs, scored on the cost model."""
from __future__ import annotations

import argparse
import json
import math

from planner.solvers.budgets import MILP_NODES, SEARCH_MOVES
from splitinfer.cli.options import add_record_option, add_scenario_options, writable_path

#: table order: each planner beside its +search twin, the references last
ORDER = ["greedy-placed", "greedy", "greedy+search", "random", "random+search", "static", "static+search",
         "ppo-raw", "ppo", "imitation-raw", "imitation", "a2c-raw", "a2c", "search", "best-known"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_options(parser)
    p = parser.add_argument_group("evaluation")
    p.add_argument("--planners", default=None,
                   help=f"comma-separated subset of {','.join(ORDER)}, names installed packages add, or classes "
                        "of your own: package.module:Class or path/to/file.py:Class (default: all built-in "
                        "planners that can plan the scenario)")
    p.add_argument("--runs", type=int, default=10, help="seeded runs (seeds SEED..SEED+RUNS-1)")
    p.add_argument("--policy", metavar="RUN_DIR|FILE.npz|MODEL.zip",
                   help="policy for ppo: a run folder, its policy.npz or a stable-baselines3 model.zip "
                        "(default: the bundled one)")
    p.add_argument("--a2c-policy", metavar="RUN_DIR|FILE.npz", help="policy for a2c (default: the bundled one)")
    p.add_argument("--search-moves", type=int, default=SEARCH_MOVES,
                   help="queue-aware local search budget per search, in evaluated moves, for every planner that searches")
    p.add_argument("--milp-nodes", type=int, default=MILP_NODES,
                   help="branch-and-bound nodes per MILP solve (static, search, exact)")
    p.add_argument("--formation-rounds", type=int, default=3,
                   help="rounds of the formation hill climb (search, best-known); each scores every neighbour "
                        "formation, about 1,600 at 50 UAVs; 0 scores only the current and a compact formation")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="safety time limit per MILP solve, seconds (a result that hits it depends on the machine)")
    add_record_option(p, "the results too")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def planner_kwargs(args: argparse.Namespace) -> dict[str, dict]:
    """Constructor arguments per planner: one search budget for all, the policies given."""
    milp = {"time_limit_s": args.time_limit, "node_limit": args.milp_nodes}
    kw: dict[str, dict] = {"static": dict(milp), "static+search": {**milp, "search_moves": args.search_moves},
                           "search": {**milp, "search_moves": args.search_moves,
                                      "formation_rounds": args.formation_rounds},
                           "best-known": {**milp, "search_moves": args.search_moves,
                                          "formation_rounds": args.formation_rounds},
                           "greedy+search": {"polish_moves": args.search_moves},
                           "random+search": {"polish_moves": args.search_moves}}
    for name, policy in (("ppo", args.policy), ("imitation", None), ("a2c", args.a2c_policy)):
        extra = {"policy": policy} if policy else {}
        kw[name] = {**extra, "polish_moves": args.search_moves}
        kw[f"{name}-raw"] = dict(extra)
    return kw


def fixed(x: float, digits: int = 4) -> str:
    """``x`` with about ``digits`` significant digits, never in scientific notation."""
    if x is None or not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))
    return f"{x:.{decimals}f}"


def run(args: argparse.Namespace) -> int:
    import sys

    from splitinfer.cli.options import scenario_from_args
    from splitinfer.core.errors import UserError

    from planner.evaluation.comparison import evaluate_planners
    from planner.planners.registry import LEARNED, available, validate
    from planner.policy.files import file_history, served_line
    from planner.policy.serving import resolve

    scenario = scenario_from_args(args)
    writable_path(args.record, "--record")
    if args.runs < 1:
        raise UserError("--runs must be >= 1")
    if args.search_moves < 0 or args.milp_nodes < 1 or args.formation_rounds < 0:
        raise UserError("--search-moves and --formation-rounds must be >= 0 and --milp-nodes >= 1")
    policies = {"ppo": args.policy, "a2c": args.a2c_policy}
    if args.planners:
        names = [n.strip() for n in args.planners.split(",") if n.strip()]
        validate(names, scenario, policies)  # before any solving
    else:
        names = [n for n in ORDER if n in available(scenario, policies)]
    seeds = list(range(scenario.seed, scenario.seed + args.runs))
    paths = {LEARNED[n]: resolve(LEARNED[n], scenario, policies.get(LEARNED[n]))[0] for n in names if n in LEARNED}
    used = {k: p.name for k, p in paths.items()}
    histories = {k: file_history(p) for k, p in paths.items()}
    trained = {k: h["trained_by"] for k, h in histories.items()}

    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("planning", total=len(names) * len(seeds))
        results, reference = evaluate_planners(scenario, names, seeds, progress=lambda n, s: bar.advance(task),
                                               planner_kwargs=planner_kwargs(args))
    doc = {"scenario": scenario.to_json(), "seeds": seeds, "search_moves": args.search_moves,
           "milp_nodes": args.milp_nodes, "reference": reference, "results": results,
           "policies": used, "trained": trained, "histories": histories,
           "command": "splitinfer " + " ".join(sys.argv[1:])}
    if args.record:
        from pathlib import Path

        Path(args.record).write_text(json.dumps(doc, indent=2))
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print_results(scenario, seeds, results, reference, args.search_moves)
    for algo in sorted(used):  # what the learned planners' networks are: the name alone does not say
        print(served_line(algo, histories[algo]))
    for r in results:
        print_refused(r, len(seeds) * scenario.slots)
    return 0


def print_refused(r: dict, slots: int) -> None:
    """A line for a planner some of whose plans the swarm would refuse (:mod:`planner.evaluation.refusal`)."""
    if r.get("refused_slots"):
        kinds = ", ".join(f"{kind} {n}" for kind, n in r["refused_by"].items())
        print(f"{r['planner']}: {r['refused_slots']} of {slots} slots' plans refused ({kinds}); "
              f"their {r['refused_requests']} requests are not in the mean (on the swarm they fail)")


def print_results(scenario, seeds, results, reference, moves) -> None:
    """A table that fits 80 columns (rich wraps it narrower), one latency unit per net; p95 and
    constraint respect per step are in ``--json``."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    scale, unit = (1e3, "ms") if scenario.net == "lenet" else (1.0, "s")

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f}%"

    from planner.evaluation.comparison import bound_note, bound_summary

    gap_head = "gap exact" if reference == "exact" else "gap bound"
    table = Table(title=f"{scenario.net}, {scenario.uavs} UAVs, {len(seeds)} runs x {scenario.slots} slots: "
                        f"mean queued latency ({unit})",
                  caption=f"search budget {moves} moves; ok: requests within every cap; "
                          f"{gap_head}: to the " + ("optimum" if reference == "exact" else "proven lower bound")
                          + "; gap best: to the best plan in the table",
                  box=box.SIMPLE_HEAD, pad_edge=False)
    for i, h in enumerate(["planner", f"mean {unit}", gap_head, "gap best", "ok", "ms/slot", "search ms"]):
        table.add_column(h, justify="left" if i == 0 else "right")
    for r in results:
        table.add_row(r["planner"].rpartition(":")[2], fixed(scale * r["mean_s"]), pct(r["gap_to_bound"]),
                      pct(r["gap_to_best"]), f"{100 * r['respect_requests']:.0f}%",
                      fixed(r["decision_ms_per_slot"], 3),
                      "-" if r["polish_ms_per_slot"] is None else fixed(r["polish_ms_per_slot"], 3))
    b = bound_summary(results)
    if b and b["bound_s"]:
        table.add_row("(bound)" if reference != "exact" else "(optimum)", fixed(scale * b["bound_s"]), "", "", "", "", "")
    Console().print(table)
    if b:
        print(bound_note(b))

