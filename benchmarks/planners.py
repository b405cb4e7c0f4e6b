"""The planner tables: every planner and its ``+search`` twin on the default and unseen scenarios.

For each scenario (LeNet, AlexNet, VGG16 with 5 UAVs on the default grid, then swarms no
bundled 5-UAV policy was trained on: other UAV counts (7 to 50), grids, device mixes and hot
cells, where the learned planners serve the net's any-swarm policy where one covers the swarm,
and say "not run" with the reason where none does) it runs ``splitinfer plan --json`` once per planner, merges the rows and writes the whole ``planners`` section of ``benchmarks/RESULTS.md``: mean
queued latency, gap to ``best-known``'s proven lower bound first (the larger of the isolated MILP
bound and the queue bound at the capture UAVs) ("gap to exact" where every slot
was solved exactly), then to the best known plan, how many slots were proven optimal, decision
time per slot, which policy each learned planner used and what trained it, and whether
the target for ``ppo-raw`` and ``imitation-raw`` (:data:`TARGET`) is met. Budgets are counts
(moves, MILP nodes), so the latencies and gaps reproduce on any machine at any load; the decision times do not.

    python -m benchmarks.planners                          # every scenario (about an hour on 2 cores)
    python -m benchmarks.planners --json-dir runs/pl       # keep one JSON per scenario and planner ...
    python -m benchmarks.planners --json-dir runs/pl --reuse --rerun ppo,ppo-raw   # ... and rerun only those
    python -m benchmarks.planners --only lenet --runs 2    # a quick check (does not match the stated runs)

The 30- and 50-UAV swarms (``unseen-lenet-30``, ``unseen-lenet-50``, ``unseen-alexnet-50``) are
held out of any-swarm training: no policy may be trained on them.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

from splitinfer.core.report import percent

ALL = ["greedy-placed", "greedy", "greedy+search", "random", "random+search", "static", "static+search",
       "ppo-raw", "ppo", "imitation-raw", "imitation", "a2c-raw", "a2c", "search", "best-known"]

#: the 30- and 50-UAV swarms' sizes: one seeded run of a few slots, and a formation climb
#: that scores only the current and a compact formation (each round scores every neighbour
#: formation, about 1,600 at 50 UAVs, at 0.16 s each), so each planner's rows take minutes:
#: with it best-known took 41 s a slot on AlexNet at 50 UAVs on 2 loaded cores
LARGE = ["--runs", "1", "--formation-rounds", "0"]
SIZE_NOTE = "one run of a few slots, formation climb of 0 rounds for search and best-known: they take tens of seconds a slot at this size"

#: name -> (plan arguments, planners, a note on the runs); 10 seeded runs each unless said
SCENARIOS = {
    "lenet": (["--net", "lenet", "--uavs", "5", "--runs", "10"], ALL, None),
    "alexnet": (["--net", "alexnet", "--uavs", "5", "--runs", "10"], ALL, None),
    "vgg16": (["--net", "vgg16", "--uavs", "5", "--runs", "10", "--milp-nodes", "100"], ALL,
              "MILP solves capped at 100 nodes"),
    "unseen-lenet-8": (["--net", "lenet", "--uavs", "8", "--grid", "7x7", "--runs", "10"], ALL, None),
    "unseen-lenet-12": (["--net", "lenet", "--uavs", "12", "--grid", "4x6", "--devices", "rpi-256,rpi-560",
                         "--hot-cells", "3", "--runs", "10"], ALL, None),
    "unseen-alexnet-7": (["--net", "alexnet", "--uavs", "7", "--grid", "6x6", "--devices", "rpi-512,rpi-256",
                          "--hot-cells", "0,35", "--runs", "10"], ALL, None),
    "unseen-vgg16-8": (["--net", "vgg16", "--uavs", "8", "--grid", "7x7", "--runs", "10", "--milp-nodes", "100"], ALL,
                       "MILP solves capped at 100 nodes, as for vgg16"),
    "unseen-lenet-30": (["--net", "lenet", "--uavs", "30", "--grid", "10x10", "--hot-cells", "4",
                         *LARGE, "--slots", "8"], ALL, SIZE_NOTE),
    "unseen-lenet-50": (["--net", "lenet", "--uavs", "50", "--grid", "12x12", "--hot-cells", "6",
                         "--devices", "rpi-512,rpi-256", *LARGE, "--slots", "5"], ALL, SIZE_NOTE),
    "unseen-alexnet-50": (["--net", "alexnet", "--uavs", "50", "--grid", "12x12", "--hot-cells", "5",
                           *LARGE, "--slots", "3"], ALL, SIZE_NOTE),
}

#: the target for ppo-raw and imitation-raw (no search): it beats greedy+search and is within this of the best known plan
TARGET = {"lenet": 0.02, "alexnet": 0.02}
TARGET_DEFAULT = 0.05


def argv_for(name: str, runs: int | None) -> list[str]:
    argv = list(SCENARIOS[name][0])
    if runs is not None:
        argv[argv.index("--runs") + 1] = str(runs)
    return argv


def plan_json(argv: list[str]) -> dict:
    """``splitinfer plan ARGV --json`` in this process; a one-line SystemExit if it refuses."""
    from splitinfer.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(["plan", *argv, "--json"])
        except SystemExit as exc:
            rc = exc.code
    if rc:
        last = (err.getvalue().strip().splitlines() or ["no message"])[-1]
        raise SystemExit(last.removeprefix("splitinfer plan: error: "))
    return json.loads(out.getvalue())


def run_scenario(name: str, runs: int | None, json_dir: Path | None, reuse: bool, rerun: set[str]) -> dict:
    """One ``plan`` run per planner (kept under ``json_dir/name/`` when given), merged into one doc."""
    from planner.evaluation.comparison import with_gaps

    argv = argv_for(name, runs)
    docs = []
    for planner in SCENARIOS[name][1]:
        path = json_dir / name / f"{planner}.json" if json_dir else None
        if path and reuse and path.is_file() and planner not in rerun:
            doc = json.loads(path.read_text())
            if doc.get("argv") != argv:
                raise SystemExit(f"{path} was run with other arguments ({doc.get('argv')}); drop --reuse")
            if "written" not in doc:
                raise SystemExit(f"{path} does not say when it was run; drop --reuse or --rerun {planner}")
        else:
            try:
                t0 = time.perf_counter()
                doc = plan_json([*argv, "--planners", planner])
                doc["wall_s"] = time.perf_counter() - t0
            except SystemExit as exc:  # e.g. a2c: no policy for this scenario
                doc = {"skipped": f"`{planner}`: {str(exc).split('; train one')[0]}"}
            doc["argv"] = argv
            doc["written"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
            doc["load"] = os.getloadavg()[0]
            if path:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(doc, indent=1))
        print(f"{name} {planner}: " + ("skipped" if "skipped" in doc else f"{doc['wall_s']:.0f} s"),
              file=sys.stderr, flush=True)
        docs.append(doc)
    ran = [d for d in docs if "skipped" not in d]
    first = ran[0]
    results, reference = with_gaps([d["results"][0] for d in ran], first["scenario"].get("mobility_cells", 0))
    policies = {}
    for d in ran:
        policies.update(d.get("policies", {}))
    return {"name": name, "argv": argv, "scenario": first["scenario"], "seeds": first["seeds"],
            "reference": reference, "results": results, "policies": policies,
            "wall_s": sum(d["wall_s"] for d in ran), "loads": [d["load"] for d in ran],
            "written": sorted(d["written"] for d in ran), "skipped": [d["skipped"] for d in docs if "skipped" in d]}


def ms(x: float) -> str:
    return f"{x:.0f}" if x >= 100 else f"{x:.3g}"  # never scientific notation


def verdict(doc: dict) -> str:
    """The target for each learned planner's own plan (``ppo-raw``, ``imitation-raw``;
    :data:`TARGET`) on this scenario, from the rows."""
    rows = {r["planner"]: r for r in doc["results"]}
    if "greedy+search" not in rows:
        return ""
    limit = TARGET.get(doc["scenario"]["net"], TARGET_DEFAULT)
    gs = rows["greedy+search"]
    out = []
    for name in (n for n in ("ppo-raw", "imitation-raw") if n in rows):
        raw = rows[name]
        ok = raw["mean_s"] < gs["mean_s"] and raw["gap_to_best"] <= limit
        out.append(f"Target ({name} beats greedy+search and is within {100 * limit:.0f} % of the best known): "
                   f"**{'met' if ok else 'not met'}** ({name} {100 * raw['gap_to_best']:+.1f} %, "
                   f"greedy+search {100 * gs['gap_to_best']:+.1f} %).")
    return " ".join(out)


def table(doc: dict) -> str:
    s = doc["scenario"]
    scale, unit = (1e3, "ms") if s["net"] == "lenet" else (1.0, "s")
    gap = "gap to exact" if doc["reference"] == "exact" else "gap to bound"
    why = SCENARIOS.get(doc["name"], (None, None, None))[2]
    head = (f"`splitinfer plan {' '.join(doc['argv'])}` ({s['net']}, {s['uavs']} UAVs, "
            f"{s['grid']['rows']}x{s['grid']['cols']}, devices {','.join(s['devices'])}, "
            f"hot cells {','.join(map(str, s['hot_cells'])) or s['n_hot_cells']}; {len(doc['seeds'])} runs x "
            f"{s['slots']} slots{'; ' + why if why else ''})")
    lines = [head, "", f"| planner | mean ({unit}) | {gap} | gap to best | decision ms/slot |", "|---|---|---|---|---|"]

    for r in doc["results"]:
        lines.append(f"| `{r['planner']}` | {scale * r['mean_s']:.4g} | {percent(r['gap_to_bound'], signed=True)} | "
                     f"{percent(r['gap_to_best'], signed=True)} | {ms(r['decision_ms_per_slot'])} |")
    from planner.evaluation.comparison import bound_note, bound_summary

    b = bound_summary(doc["results"])
    if b and b["bound_s"]:
        lines.append(f"| ({'optimum' if doc['reference'] == 'exact' else 'bound'}) | {scale * b['bound_s']:.4g} | | | |")
    notes = [bound_note(b) + "."] if b else []
    if doc["policies"]:
        from planner.policy.files import trained_by_file

        notes.append("Policies: " + ", ".join(f"{k} `{v}` ({trained_by_file(v)})"
                                              for k, v in sorted(doc["policies"].items())) + ".")
    names = {r["planner"] for r in doc["results"]}
    why_not: dict[str, list[str]] = {}  # one reason, the planners it stopped
    for line in doc["skipped"]:
        who, _, why = line.partition(": ")
        why_not.setdefault(why, []).append(who)
    notes += [f"Not run: {', '.join(who)}: {why}." for why, who in why_not.items()]
    v = verdict(doc)
    if v:
        notes.append(v)
    return "\n".join(lines + ([""] + [" ".join(notes)] if notes else [])) + "\n"


def compact(docs: list[dict]) -> str:
    """One table for the README: each planner's gap to the proven bound (and to the best known plan), per scenario."""
    names = [n for n in ALL if any(r["planner"] == n for d in docs for r in d["results"])]
    head = [d["name"] for d in docs]
    lines = ["| planner | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for n in names:
        cells = []
        for d in docs:
            r = next((r for r in d["results"] if r["planner"] == n), None)
            cells.append("-" if r is None or r["gap_to_bound"] is None else
                         f"{100 * r['gap_to_bound']:+.1f} % ({100 * r['gap_to_best']:+.1f} %)")
        lines.append(f"| `{n}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


INTRO = ("Every planner beside its `+search` twin over the same seeded runs, scored on the cost model "
         "(`splitinfer plan`, one run per planner, rows merged): mean FIFO-queued latency per request; first "
         "the gap to the proven lower bound on the queued total, valid for every formation the slot allows: per "
         "slot the larger of the isolated-latency MILP optimum under the caps and the queue bound at the capture "
         "UAVs (the requests a UAV captures share its compute and radio until their routes leave it: that "
         "schedule solved exactly, every link at the best rate the grid allows); a slot is proven optimal where "
         "`best-known` listed every plan or its plan meets that bound (\"gap to exact\" only where every slot "
         "was); then the gap to the best plan any planner found (a heuristic's plan wherever a slot was not "
         "proven); decision time per slot. Every search is budgeted in "
         "evaluated moves ({moves}) and MILP nodes, never seconds, so the latencies and gaps are the same on "
         "any machine at any load; only the decision times depend on the machine and its load: load average "
         "{load} (1 min) over the runs. The default "
         "scenarios use the bundled 5-UAV policies; the \"unseen\" swarms fit no 5-UAV policy, so the "
         "learned planners serve the net's any-swarm policy there where one covers the swarm (under each table, "
         "those not run and why). The 30- and 50-UAV swarms are held out of any-swarm training and run one "
         "seeded run of 3-8 slots with a formation climb of 0 rounds for `search` and `best-known` (each round "
         "scores every neighbour formation, about 1,600 at 50 UAVs), so their rows take minutes. Learned planners are named for "
         "what trained their weights: `ppo` has PPO steps, `imitation` imitated the search alone; under each table, "
         "what trained each policy, and its wall time. Wall time of the runs (each planner's own run, summed; a row reused with --reuse counts the run it came from, written {written}): {wall}.\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--only", default=",".join(SCENARIOS), help="comma-separated scenario names")
    p.add_argument("--runs", type=int, default=None, help="override every scenario's runs (quick checks)")
    p.add_argument("--json-dir", type=Path, default=None, help="keep each planner's JSON here")
    p.add_argument("--reuse", action="store_true", help="take a planner's JSON from --json-dir where present")
    p.add_argument("--rerun", default="", help="with --reuse: planners to run again anyway (e.g. after retraining)")
    p.add_argument("--no-write", action="store_true", help="print the tables, leave RESULTS.md alone")
    a = p.parse_args()
    unknown = set(a.only.split(",")) - set(SCENARIOS)
    if unknown:
        raise SystemExit(f"unknown scenario(s) {', '.join(sorted(unknown))}; choose from {', '.join(SCENARIOS)}")
    parts, loads, wall, docs = [], [], [], []
    for name in a.only.split(","):
        doc = run_scenario(name, a.runs, a.json_dir, a.reuse, set(filter(None, a.rerun.split(","))))
        docs.append(doc)
        parts.append(table(doc))
        loads += doc["loads"]
        wall.append(f"{name} {doc['wall_s'] / 60:.0f} min")
        print(parts[-1], flush=True)
    summary = ("Gap to the proven lower bound (in brackets: to the best known plan), per scenario "
               "(the tables below):\n\n" + compact(docs))
    print(summary, flush=True)
    if a.no_write:
        return 0
    from planner.solvers.budgets import SEARCH_MOVES

    stamps = sorted(w for d in docs for w in d["written"])
    intro = INTRO.format(moves=SEARCH_MOVES, load=f"{min(loads):.1f}-{max(loads):.1f}", wall=", ".join(wall),
                         written=f"{stamps[0]} to {stamps[-1]}")
    from benchmarks._results import update_section

    left = [n for n in SCENARIOS if n not in a.only.split(",")]
    if left:
        intro += (f"\nNot in this run: {', '.join(left)} (`python -m benchmarks.planners --only {','.join(left)}` "
                  "makes its tables; this section holds only the scenarios run).\n")
    update_section("planners", intro + "\n" + summary + "\n" + "\n".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
