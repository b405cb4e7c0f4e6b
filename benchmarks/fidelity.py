"""Fidelity benchmark: does the real swarm take as long as the cost model predicts?

Runs the real runtime (worker processes, Zenoh, throttled compute, paced radio) on the default
preset with 5 UAVs, per net and planner, several runs each, with the time dilation ``auto``
picks and again at F = 1, and reports per row: median and p95 of measured/predicted (per
request; prediction from splitinfer.plan.evaluate with FIFO queueing), the absorbed host lag
(p95 per request), e2e/predicted (the coordinator's own stopwatch), late jobs and transfers,
and the dilation used. Targets: median 1.00-1.05 and p95 <= 1.15 with the dilation auto picks.

    python benchmarks/fidelity.py                                  # everything (about 40 min here)
    python benchmarks/fidelity.py --nets lenet --planners greedy --runs 2 --dilations auto
    python benchmarks/fidelity.py --out fidelity.json              # every run's row as JSON

Not a test: timings depend on the host (2 cores here, 5 workers + coordinator).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MEDIAN_BAND, P95_MAX = (1.00, 1.05), 1.15
#: The issue's workloads: LeNet 200 requests; AlexNet and VGG16 small (slot lengths: splitinfer.defaults).
WORKLOADS = {"lenet": {"requests": 200, "slots": 20}, "alexnet": {"requests": 12, "slots": 6},
             "vgg16": {"requests": 3, "slots": 1}}


def run_once(net: str, planner: str, dilation: str, seed: int, uavs: int = 5) -> dict:
    from splitinfer.defaults import resolve
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve("default", overrides={"net": net, "uavs": uavs, "seed": seed, **WORKLOADS[net]})
    t0 = time.monotonic()
    result = run_launch(LaunchConfig(scenario, planner=planner,
                                     time_dilation=dilation if dilation == "auto" else float(dilation)))
    s = result.summary
    return {
        "net": net, "planner": planner, "dilation_asked": dilation, "dilation": s["dilation"],
        "dilation_why": s.get("dilation_why", ""), "seed": seed, **WORKLOADS[net],
        "completed": s["completed"], "failed": s["failed"],
        "median_ratio": s["median_ratio"], "ratio_p95": s["ratio_p95"],
        "lag_request_p95_s": s["absorbed_lag"]["request_p95_s"], "lag_hop_p95_s": s["absorbed_lag"]["hop_p95_s"],
        "lag_share": s["absorbed_lag"]["share"],
        "e2e_ratio_p50": s["e2e_ratio_p50"], "e2e_ratio_p95": s["e2e_ratio_p95"],
        "late_jobs": s["late_jobs"], "late_transfers": s["late_transfers"], "overruns": s["overruns"],
        "matches_reference": s["matches_reference"], "warnings": s["warnings"],
        "wall_s": time.monotonic() - t0,
    }


def _med(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if r[key] is not None]
    return statistics.median(vals) if vals else None


def aggregate(rows: list[dict]) -> dict:
    """One table row from several runs: the median over runs of each run's figure, and the range."""
    med = [r["median_ratio"] for r in rows if r["median_ratio"] is not None]
    p95 = [r["ratio_p95"] for r in rows if r["ratio_p95"] is not None]
    return {
        "net": rows[0]["net"], "planner": rows[0]["planner"], "dilation_asked": rows[0]["dilation_asked"],
        "dilations": sorted({r["dilation"] for r in rows}), "runs": len(rows),
        "median_ratio": _med(rows, "median_ratio"), "median_range": (min(med), max(med)) if med else None,
        "ratio_p95": _med(rows, "ratio_p95"), "p95_range": (min(p95), max(p95)) if p95 else None,
        "lag_request_p95_s": _med(rows, "lag_request_p95_s"), "e2e_ratio_p50": _med(rows, "e2e_ratio_p50"),
        "late_jobs": _med(rows, "late_jobs"), "late_transfers": _med(rows, "late_transfers"),
        "failed": sum(r["failed"] for r in rows), "completed": sum(r["completed"] for r in rows),
        "warned": sum(1 for r in rows if r["warnings"]),
    }


def verdict(a: dict) -> str:
    m, p = a["median_ratio"], a["ratio_p95"]
    if m is None:
        return "NO DATA"
    ok = MEDIAN_BAND[0] - 1e-3 <= m <= MEDIAN_BAND[1] and p <= P95_MAX and not a["failed"]
    return "PASS" if ok else "FAIL"


def markdown(aggs: list[dict], note: str) -> str:
    def f(v, d=3):
        return "-" if v is None else f"{v:.{d}f}"

    lines = [note, "",
             "| net | planner | dilation | runs | median measured/predicted (range) | p95 (range) | "
             "absorbed lag p95 per request | e2e/predicted | late jobs / transfers | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for a in aggs:
        dil = "/".join(f"{d:g}" for d in a["dilations"])
        dil = f"auto: {dil}" if a["dilation_asked"] == "auto" else dil
        mr, pr = a["median_range"] or (None, None), a["p95_range"] or (None, None)
        lag = a["lag_request_p95_s"]
        lines.append(f"| {a['net']} | {a['planner']} | {dil} | {a['runs']} | {f(a['median_ratio'])} "
                     f"({f(mr[0])}-{f(mr[1])}) | {f(a['ratio_p95'])} ({f(pr[0])}-{f(pr[1])}) | "
                     f"{'-' if lag is None else f'{lag * 1e3:.3f} ms'} | {f(a['e2e_ratio_p50'])} | "
                     f"{f(a['late_jobs'], 0)} / {f(a['late_transfers'], 0)} | {verdict(a)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from splitinfer.cli import DefaultsFormatter

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=DefaultsFormatter)
    p.add_argument("--nets", default="lenet,alexnet,vgg16")
    p.add_argument("--planners", default="greedy,ppo")
    p.add_argument("--dilations", default="auto,1", help="auto and/or factors, comma-separated")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--runs-vgg16", type=int, help="runs for VGG16 (each takes about 2 minutes here)")
    p.add_argument("--seed", type=int, default=0, help="first seed; run k uses seed + k")
    p.add_argument("--out", help="write every run's row and the aggregates as JSON")
    p.add_argument("--results", action="store_true", help="rewrite this script's section of benchmarks/RESULTS.md")
    args = p.parse_args(argv)
    rows, aggs = [], []
    for net in [n.strip() for n in args.nets.split(",") if n.strip()]:
        for planner in [x.strip() for x in args.planners.split(",") if x.strip()]:
            auto_chose: set[float] = set()
            for dilation in [d.strip() for d in args.dilations.split(",") if d.strip()]:
                runs = args.runs_vgg16 if net == "vgg16" and args.runs_vgg16 else args.runs
                group = []
                if dilation != "auto" and auto_chose == {float(dilation)}:
                    # auto picked this factor already: the same runs stand for it
                    group = [dict(r, dilation_asked=dilation) for r in rows
                             if r["net"] == net and r["planner"] == planner and r["dilation_asked"] == "auto"]
                for k in range(0 if group else runs):
                    row = run_once(net, planner, dilation, args.seed + k)
                    print(f"{net:8s} {planner:6s} F={row['dilation']:<5g} seed {row['seed']}: median "
                          f"{row['median_ratio']:.3f} p95 {row['ratio_p95']:.3f} lag p95 "
                          f"{row['lag_request_p95_s'] * 1e3:.3f} ms e2e/pred {row['e2e_ratio_p50']:.3f} "
                          f"late {row['late_jobs']}/{row['late_transfers']} failed {row['failed']} "
                          f"({row['wall_s']:.0f} s)", flush=True)
                    if row["dilation_why"] and k == 0:
                        print(f"         {row['dilation_why']}", flush=True)
                    group.append(row)
                rows += [r for r in group if r not in rows]
                if dilation == "auto":
                    auto_chose = {r["dilation"] for r in group}
                a = aggregate(group)
                aggs.append(a)
                print(f"  -> {net} {planner} dilation {dilation}: median {a['median_ratio']:.3f} "
                      f"p95 {a['ratio_p95']:.3f} over {a['runs']} runs: {verdict(a)}", flush=True)
    note = (f"`python benchmarks/fidelity.py {' '.join(argv if argv is not None else sys.argv[1:])}`: "
            "5 UAVs, default preset; per row the median over runs of each run's median and p95 of "
            "measured/predicted per request (range over runs in brackets). Targets: median "
            f"{MEDIAN_BAND[0]:.2f}-{MEDIAN_BAND[1]:.2f}, p95 <= {P95_MAX:.2f}.")
    table = markdown(aggs, note)
    print("\n" + table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # e.g. runs/, which .gitignore covers
        Path(args.out).write_text(json.dumps({"runs": rows, "aggregates": aggs}, indent=1))
    if args.results:
        from benchmarks._results import update_section

        update_section("fidelity", table)
    return 0 if all(verdict(a) == "PASS" for a in aggs if a["dilation_asked"] == "auto") else 1


if __name__ == "__main__":
    sys.exit(main())
