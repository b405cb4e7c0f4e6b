"""Scale benchmark: ``splitinfer launch`` with 20 and 50 LeNet UAVs, as a user runs it.

Runs ``python -m splitinfer launch --net lenet --uavs N --grid GxG --planner P --record run.json``
(LeNet's launch defaults for requests and slots) for each size, samples the PSS of the
launch process and everything below it every half second, and reports wall time, start-up,
requests completed, logits bitwise equal to the unsplit model, worker processes, peak memory
per UAV (workers and fork server; and with the coordinator) and the measured/predicted ratio.

and runs ``splitinfer bench`` (offline, greedy) on a 20-UAV LeNet swarm the same way.

    python -m benchmarks.scale                          # 20 UAVs on 7x7, 50 UAVs on 10x10, greedy; bench at 20
    python -m benchmarks.scale --sizes 20:7 --planner ppo --bench none

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TARGET_MB_PER_UAV = 150


def run_size(uavs: int, grid: int, planner: str, extra: list[str]) -> dict:
    from benchmarks._memory import PeakSampler, pss_bytes

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        cmd = [sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", str(uavs),
               "--grid", f"{grid}x{grid}", "--planner", planner, "--record", str(out), *extra]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        coord_peak = 0
        with PeakSampler(proc.pid) as below:
            while proc.poll() is None:
                coord_peak = max(coord_peak, pss_bytes(proc.pid))
                time.sleep(0.5)
        stdout, stderr = proc.communicate()
        wall = time.monotonic() - t0
        if not out.exists():
            return {"uavs": uavs, "grid": grid, "planner": planner, "rc": proc.returncode, "wall_s": wall,
                    "error": (stderr.strip().splitlines() or ["?"])[-1]}
        d = json.loads(out.read_text())
    s = d["summary"]
    return {"uavs": uavs, "grid": grid, "planner": planner, "rc": proc.returncode, "wall_s": wall,
            "startup_s": s["startup_s"], "run_s": s["run_s"], "completed": s["completed"], "failed": s["failed"],
            "requests": s["requests"], "matches_reference": s["matches_reference"], "processes": s.get("processes"),
            "median_ratio": s.get("median_ratio"), "workers_peak_pss": below.peak, "workers_procs": below.procs,
            "coordinator_peak_pss": coord_peak, "policy": s.get("policy"),  # a learned planner's file, its training
            "command": "python -m splitinfer " + " ".join(cmd[3:-2])}


def run_bench(uavs: int, grid: int, planner: str, requests: int) -> dict:
    """``splitinfer bench`` (offline: every request of a slot at once) on a LeNet swarm of ``uavs``."""
    from benchmarks._memory import PeakSampler

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "splitinfer", "bench", "--net", "lenet", "--uavs", str(uavs),
               "--grid", f"{grid}x{grid}", "--planners", planner, "--loadgen-scenario", "offline",
               "--requests", str(requests), "--slots", "5", "--out", tmp, "--json"]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT)
        with PeakSampler(proc.pid) as below:
            stdout, stderr = proc.communicate()
        wall = time.monotonic() - t0
    row = {"uavs": uavs, "grid": grid, "planner": planner, "rc": proc.returncode, "wall_s": wall,
           "workers_peak_pss": below.peak, "command": "python -m splitinfer " + " ".join(cmd[3:-3]) + " --json"}
    try:
        doc = json.loads(stdout)
        p = doc["planners"][0]
        row.update(completed=p["completed"], requests=p["requests"], failed=p["failed"],
                   ratio_median=p.get("ratio_median"), startup_s=doc.get("startup_s"))
    except (ValueError, KeyError, IndexError):
        row["error"] = (stderr.strip().splitlines() or ["?"])[-1][:200]
    return row


def markdown(rows: list[dict], load: str, bench: dict | None = None) -> str:
    from benchmarks._results import policy_notes, table

    body = []
    for r in rows:
        if "error" in r:
            body.append([r["uavs"], f"{r['grid']}x{r['grid']}", r["planner"], "-", f"{r['wall_s']:.0f} s", "-",
                         f"failed: {r['error']}", "-", "-", "-"])
            continue
        per = r["workers_peak_pss"] / r["uavs"] / 2**20
        total = (r["workers_peak_pss"] + r["coordinator_peak_pss"]) / r["uavs"] / 2**20
        verdict = "meets" if per <= TARGET_MB_PER_UAV else "misses"
        body.append([r["uavs"], f"{r['grid']}x{r['grid']}", r["planner"], r["processes"], f"{r['wall_s']:.1f} s",
                     f"{r['startup_s']:.1f} s", f"{r['completed']}/{r['requests']} ({r['matches_reference']} bitwise)",
                     f"{per:.0f} MB ({verdict} {TARGET_MB_PER_UAV} MB)", f"{total:.0f} MB",
                     "-" if r["median_ratio"] is None else f"{r['median_ratio']:.2f}"])
    text = ("`splitinfer launch --net lenet` at scale (LeNet's launch defaults for requests and slots), "
            "worker grouping chosen automatically. Memory: peak PSS sampled every 0.5 s, per UAV, of the worker "
            "processes and the fork server, and with the coordinator added. Shared machine: other jobs were "
            f"running ({load}).\n\n")
    text += table(["UAVs", "grid", "planner", "worker processes", "wall", "start-up", "requests done",
                   "PSS per UAV (workers)", "with coordinator", "measured/predicted median"], body)
    text += "\nCommands: " + "; ".join(f"`{r['command']}`" for r in rows if "command" in r) + "\n"
    notes = policy_notes({f"{r['uavs']} UAVs, {r['planner']}": r["policy"] for r in rows if r.get("policy")})
    text += "\n".join(notes) + "\n" if notes else ""
    if bench:
        if "error" in bench:
            text += f"\n`splitinfer bench` at {bench['uavs']} UAVs failed: {bench['error']}\n"
        else:
            ratio = "-" if bench["ratio_median"] is None else f"{bench['ratio_median']:.2f}"
            text += (f"\n`splitinfer bench` (offline, {bench['planner']}) on {bench['uavs']} LeNet UAVs: "
                     f"{bench['completed']}/{bench['requests']} requests completed, measured/predicted median {ratio}, "
                     f"wall {bench['wall_s']:.1f} s, peak PSS {bench['workers_peak_pss'] / bench['uavs'] / 2**20:.0f} MB "
                     f"per UAV: `{bench['command']}`\n")
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="20:7,50:10", help="UAVs:grid side pairs (default 20:7,50:10)")
    ap.add_argument("--planner", default="greedy")
    ap.add_argument("--bench", default="20:7", help="UAVs:grid of a splitinfer bench run, or none")
    ap.add_argument("--bench-requests", type=int, default=100)
    ap.add_argument("--out", type=Path, help="write the rows as JSON")
    ap.add_argument("--no-results", action="store_true", help="do not rewrite benchmarks/RESULTS.md")
    args, extra = ap.parse_known_args()
    from benchmarks._results import load_average, update_section

    rows = []
    for pair in args.sizes.split(","):
        n, g = (int(x) for x in pair.split(":"))
        row = run_size(n, g, args.planner, extra)
        rows.append(row)
        print(json.dumps(row), flush=True)
    bench = None
    if args.bench != "none":
        n, g = (int(x) for x in args.bench.split(":"))
        bench = run_bench(n, g, args.planner, args.bench_requests)
        print(json.dumps(bench), flush=True)
    for r in rows:
        if "error" in r:
            print(f"{r['uavs']} UAVs: failed: {r['error']}")
        else:
            print(f"{r['uavs']} UAVs ({r['processes']} processes): wall {r['wall_s']:.1f} s, start-up "
                  f"{r['startup_s']:.1f} s, {r['completed']}/{r['requests']} completed, workers' peak PSS "
                  f"{r['workers_peak_pss'] / r['uavs'] / 2**20:.0f} MB/UAV")
    load = load_average()
    if args.out:
        args.out.write_text(json.dumps({"launch": rows, "bench": bench}, indent=1))
    if not args.no_results:
        update_section("scale", markdown(rows, load, bench))
    return 0


if __name__ == "__main__":
    sys.exit(main())
