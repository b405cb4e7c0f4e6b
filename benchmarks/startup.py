"""Start-up benchmark: how long until a LeNet swarm is ready to serve, and what each UAV costs in memory.

For 5, 20 and 50 UAVs it launches short LeNet runs (greedy planner, 20 requests over 2 slots) with
workers started as fresh interpreters (``spawn``) and forked from the fork server (``fork``), one
after another in the same process, alternating, and reports per configuration the median
start-up time (``summary.startup_s``: from the coordinator's start until every worker is
configured and matched), the ratio against ``spawn`` in the same run, and the memory per UAV
measured as PSS of all worker processes (and the fork server) when the swarm is ready.

    python benchmarks/startup.py                       # the full matrix, about 5 minutes here
    python benchmarks/startup.py --uavs 5 --repeats 5  # just the 5-UAV comparison

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

GRID = {5: 5, 20: 7, 50: 10}
#: (start method, UAVs per process: None = automatic) per swarm size. One UAV per spawned process
#: at 50 UAVs would need 50 x 0.65 GB for torch alone: not run.
MATRIX = {5: [("spawn", None), ("fork", None)],
          20: [("spawn", None), ("fork", None), ("fork", 1)],
          50: [("spawn", None), ("fork", None)]}


def run_once(uavs: int, method: str, per_process: int | None, seed: int) -> dict:
    from _memory import tree_pss

    from splitinfer.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.hooks import Hooks

    mem = {}

    class AtReady(Hooks):
        def phase(self, text: str) -> None:
            if text.startswith("swarm ready"):
                mem["pss"], mem["procs"] = tree_pss()

    g = GRID.get(uavs, 10)
    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": uavs, "requests": 20, "slots": 2,
                                                      "seed": seed, "grid.rows": g, "grid.cols": g})
    t0 = time.monotonic()
    result = run_launch(LaunchConfig(scenario, planner="greedy", start_method=method, uavs_per_process=per_process,
                                     swarm=f"bench-startup-{method}"), AtReady())
    s = result.summary
    return {"uavs": uavs, "method": method, "per_process": per_process, "processes": s["processes"],
            "startup_s": s["startup_s"], "wall_s": time.monotonic() - t0, "completed": s["completed"],
            "failed": s["failed"], "matches_reference": s["matches_reference"],
            "pss_bytes": mem.get("pss", 0), "pss_procs": mem.get("procs", 0)}


def summarize(rows: list[dict]) -> list[dict]:
    out = []
    keys = []
    for r in rows:
        k = (r["uavs"], r["method"], r["per_process"])
        if k not in keys:
            keys.append(k)
    for k in keys:
        rs = [r for r in rows if (r["uavs"], r["method"], r["per_process"]) == k]
        out.append({"uavs": k[0], "method": k[1], "per_process": k[2], "processes": rs[0]["processes"],
                    "runs": len(rs), "startup_s": statistics.median(r["startup_s"] for r in rs),
                    "startup_all": [round(r["startup_s"], 2) for r in rs],
                    "pss_per_uav": statistics.median(r["pss_bytes"] for r in rs) / k[0],
                    "completed": sum(r["completed"] for r in rs), "requests": 20 * len(rs),
                    "matches_reference": sum(r["matches_reference"] for r in rs)})
    for row in out:
        base = next((b for b in out if b["uavs"] == row["uavs"] and b["method"] == "spawn"
                     and b["per_process"] == row["per_process"]), None) or \
            next((b for b in out if b["uavs"] == row["uavs"] and b["method"] == "spawn"), None)
        row["vs_spawn"] = base["startup_s"] / row["startup_s"] if base else None
    return out


def markdown(summary: list[dict], load: str) -> str:
    from _results import table

    rows = []
    for r in summary:
        rows.append([r["uavs"], r["method"], r["processes"], "auto" if r["per_process"] is None else r["per_process"],
                     f"{r['startup_s']:.2f} s", ", ".join(f"{v:.1f}" for v in r["startup_all"]),
                     "-" if r["vs_spawn"] is None or r["method"] == "spawn" else f"{r['vs_spawn']:.2f}x faster",
                     f"{r['pss_per_uav'] / 2**20:.0f} MB",
                     f"{r['completed']}/{r['requests']} ({r['matches_reference']} bitwise)"])
    text = ("Start-up of a LeNet swarm (greedy, 20 requests / 2 slots per run) until every worker is configured, "
            "median of the runs; memory = PSS of all worker processes and the fork server at that moment, "
            "per UAV (the coordinator not counted). `spawn` = a fresh interpreter per worker process, "
            "`fork` = forked from the fork server. Runs alternate between start methods in one process. "
            f"Shared machine: other jobs were running ({load}); compare within a row group, not across sections.\n\n")
    text += table(["UAVs", "start", "processes", "UAVs/process", "start-up (median)", "runs (s)", "vs spawn",
                   "PSS per UAV", "requests done"], rows)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--uavs", type=int, action="append", help="swarm sizes (default 5, 20, 50)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration at 5 UAVs (1 beyond)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, help="write every run as JSON")
    ap.add_argument("--no-results", action="store_true", help="do not rewrite benchmarks/RESULTS.md")
    args = ap.parse_args()
    from _results import load_average, update_section

    sizes = args.uavs or [5, 20, 50]
    rows = []
    for n in sizes:
        configs = MATRIX.get(n, [("spawn", None), ("fork", None)])
        repeats = args.repeats if n <= 5 else 1
        for rep in range(repeats):
            for method, per in configs:
                row = run_once(n, method, per, args.seed + rep)
                rows.append(row)
                print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}),
                      file=sys.stderr, flush=True)
    summary = summarize(rows)
    load = load_average()
    for r in summary:
        print(f"{r['uavs']:3d} UAVs {r['method']:5s} {r['processes']:2d} procs: start-up {r['startup_s']:.2f} s "
              f"({r['startup_all']}), PSS {r['pss_per_uav'] / 2**20:.0f} MB/UAV"
              + (f", {r['vs_spawn']:.2f}x vs spawn" if r["vs_spawn"] and r["method"] != "spawn" else ""))
    if args.out:
        args.out.write_text(json.dumps({"runs": rows, "summary": summary}, indent=1))
    if not args.no_results:
        update_section("startup", markdown(summary, load))
    return 0


if __name__ == "__main__":
    sys.exit(main())
