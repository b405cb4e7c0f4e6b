"""Fidelity benchmark: does the real swarm take as long as the cost model predicts?

Runs the real runtime (worker processes, Zenoh, throttled compute, paced radio) on the default
preset with 5 UAVs for LeNet and AlexNet, and reports per net the ladder of measured/predicted
latency ratios (per request, prediction from splitinfer.plan.evaluate with FIFO queueing), the
overruns, and a verdict against the target band 1.00-1.10 for the median.

    python benchmarks/fidelity.py                      # both nets, the default workloads (splitinfer.defaults)
    python benchmarks/fidelity.py --nets lenet --requests 400 --out runs/fidelity.json

Not a test: timings depend on the host (2 cores here, 5 workers + coordinator).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET = (1.00, 1.10)


def run_net(net: str, uavs: int, seed: int, requests: int | None, slots: int | None, planner: str) -> dict:
    from splitinfer.defaults import resolve
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.records import percentile

    given = {k: v for k, v in (("requests", requests), ("slots", slots)) if v}
    scenario = resolve("default", overrides={"net": net, "uavs": uavs, "seed": seed, **given})
    w = {"requests": scenario.requests, "slots": scenario.slots}
    t0 = time.monotonic()
    result = run_launch(LaunchConfig(scenario, planner=planner))
    wall = time.monotonic() - t0
    done = [r for r in result.records if r.status == "completed"]
    ratios = [r.measured_s / r.predicted_s for r in done]
    s = result.summary
    return {
        "net": net, "uavs": uavs, "seed": seed, "planner": planner, **w,
        "completed": s["completed"], "failed": s["failed"],
        "ratio_ladder": {f"p{q}": percentile(ratios, q) for q in (5, 50, 90, 95, 99)},
        "median_ratio": percentile(ratios, 50),
        "measured_p50_s": s["measured_p50_s"], "predicted_p50_s": s["predicted_p50_s"],
        "measured_p95_s": s["measured_p95_s"], "predicted_p95_s": s["predicted_p95_s"],
        "overruns": s["overruns"], "overrun_s": s["overrun_s"], "late_jobs": s["late_layers"],
        "late_transfers": s["late_transfers"], "matches_reference": s["matches_reference"],
        "bytes_sent": s["shared_bytes_sent"], "bytes_received": s["shared_bytes_received"],
        "wall_s": wall, "startup_s": s["startup_s"],
        "command": f"python benchmarks/fidelity.py --nets {net} --uavs {uavs} --seed {seed} "
                   f"--requests {w['requests']} --slots {w['slots']} --planner {planner}",
    }


def verdict(row: dict) -> str:
    m = row["median_ratio"]
    if m is None:
        return "NO DATA (no request completed)"
    ok = TARGET[0] - 1e-3 <= m <= TARGET[1]
    why = f"median measured/predicted {m:.3f}, target {TARGET[0]:.2f}-{TARGET[1]:.2f}"
    if row["failed"]:
        why += f"; {row['failed']} requests failed"
    return ("PASS: " if ok and not row["failed"] else "FAIL: ") + why


def main(argv: list[str] | None = None) -> int:
    from splitinfer.cli import DefaultsFormatter

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=DefaultsFormatter)
    p.add_argument("--nets", default="lenet,alexnet", help="comma-separated nets to run, one swarm each")
    p.add_argument("--uavs", type=int, default=5, help="UAVs (worker processes) per swarm")
    p.add_argument("--seed", type=int, default=0, help="seed for weights, workload and planner")
    p.add_argument("--requests", type=int, help="requests per run (default: 4 a slot, splitinfer.defaults)")
    p.add_argument("--slots", type=int, help="slots per run (default: the net's, splitinfer.defaults)")
    p.add_argument("--planner", default="greedy", help="planner deciding every slot")
    p.add_argument("--out", metavar="FILE.json", help="also write the rows as JSON (default: print only)")
    args = p.parse_args(argv)
    rows = []
    for net in args.nets.split(","):
        row = run_net(net.strip(), args.uavs, args.seed, args.requests, args.slots, args.planner)
        row["verdict"] = verdict(row)
        rows.append(row)
        lad = row["ratio_ladder"]
        print(f"{net:8s} {row['completed']:4d} done  measured/predicted p5 {lad['p5']:.3f}  p50 {lad['p50']:.3f}  "
              f"p90 {lad['p90']:.3f}  p95 {lad['p95']:.3f}  p99 {lad['p99']:.3f} | p50 {row['measured_p50_s'] * 1e3:.2f} ms"
              f" vs {row['predicted_p50_s'] * 1e3:.2f} ms | overruns {row['overruns']} | wall {row['wall_s']:.0f} s",
              flush=True)
        print(f"         {row['verdict']}\n         {row['command']}", flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # e.g. runs/, which .gitignore covers
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0 if all(r["verdict"].startswith("PASS") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
