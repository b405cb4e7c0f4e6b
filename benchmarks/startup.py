"""Start-up benchmark: how long ``splitinfer launch`` takes until the swarm is ready, and what each UAV costs in memory.

Each run is ``python -m splitinfer launch --net NET --uavs N --grid GxG --planner greedy
--start-method M`` as a user types it, timed from the moment the command starts (its own
imports included) to its "swarm ready" line; at that line the PSS of every process below the
launch (worker processes and the fork server) is sampled, then the launch is interrupted
(Ctrl-C: the workers stop as in any interrupted launch). Runs alternate between start methods,
so both see the same load. Per configuration it reports the median time to ready, the ratio
against ``spawn`` in the same run, the coordinator's own share (``summary.startup_s`` is not
used: it starts after the coordinator's imports) and the PSS per UAV.

    python -m benchmarks.startup                                # LeNet 5/20/50 and AlexNet 5, both methods
    python -m benchmarks.startup --sizes 5 --repeats 5 --nets lenet   # just the 5-UAV comparison

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

GRID = {5: 5, 20: 7, 50: 10}
METHODS = ("spawn", "fork")
TARGET_S = 5.0
#: the fork server's own line: "fork server imported torch and the runtime in 2.3 s"
_IMPORTED = re.compile(r"fork server imported torch and the runtime in ([0-9.]+) s")


def run_once(net: str, uavs: int, method: str, timeout_s: float) -> dict:
    """One launch until "swarm ready": seconds from exec, PSS below it, then Ctrl-C."""
    from benchmarks._memory import pss_bytes, tree_pss

    g = GRID.get(uavs, 10)
    cmd = [sys.executable, "-m", "splitinfer", "launch", "--net", net, "--uavs", str(uavs), "--grid", f"{g}x{g}",
           "--planner", "greedy", "--requests", "10", "--slots", "1", "--start-method", method]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    row = {"net": net, "uavs": uavs, "method": method, "command": "splitinfer " + " ".join(cmd[3:])}
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            m = _IMPORTED.search(line)
            if m:
                row["server_import_s"] = float(m.group(1))
                row["server_ready_s"] = time.monotonic() - t0
            if "waiting for" in line and "workers" in line:
                row["workers_started_s"] = time.monotonic() - t0  # the coordinator's own preparation is done
            if "swarm ready" in line:
                row["ready_s"] = time.monotonic() - t0
                row["pss_bytes"], row["pss_procs"] = tree_pss(proc.pid)
                row["coordinator_pss_bytes"] = pss_bytes(proc.pid)
                proc.send_signal(signal.SIGINT)
                break
        proc.stderr.read()
        proc.wait()
    finally:
        timer.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if "ready_s" not in row:
        row["error"] = (lines[-1].strip() if lines else "no output")[:200]
    return row


def summarize(rows: list[dict]) -> list[dict]:
    keys: list[tuple] = []
    for r in rows:
        if (r["net"], r["uavs"], r["method"]) not in keys:
            keys.append((r["net"], r["uavs"], r["method"]))
    out = []
    for k in keys:
        rs = [r for r in rows if (r["net"], r["uavs"], r["method"]) == k and "ready_s" in r]
        if not rs:
            out.append({"net": k[0], "uavs": k[1], "method": k[2], "runs": 0,
                        "error": next(r.get("error", "?") for r in rows if (r["net"], r["uavs"], r["method"]) == k)})
            continue
        med = lambda key: statistics.median(r[key] for r in rs) if all(key in r for r in rs) else None  # noqa: E731
        out.append({"net": k[0], "uavs": k[1], "method": k[2], "runs": len(rs), "ready_s": med("ready_s"),
                    "ready_all": [round(r["ready_s"], 2) for r in rs], "workers_started_s": med("workers_started_s"),
                    "server_import_s": med("server_import_s"), "pss_per_uav": med("pss_bytes") / k[1],
                    "processes": statistics.median(r["pss_procs"] for r in rs),
                    "coordinator_pss": med("coordinator_pss_bytes")})
    for row in out:
        base = next((b for b in out if b["net"] == row["net"] and b["uavs"] == row["uavs"] and b["method"] == "spawn"
                     and b.get("ready_s")), None)
        row["vs_spawn"] = base["ready_s"] / row["ready_s"] if base and row.get("ready_s") else None
        row["pss_vs_spawn"] = base["pss_per_uav"] / row["pss_per_uav"] if base and row.get("ready_s") else None
    return out


def markdown(summary: list[dict], load: str) -> str:
    from benchmarks._results import table

    rows = []
    for r in summary:
        if not r.get("runs"):
            rows.append([r["net"], r["uavs"], r["method"], "-", f"failed: {r['error']}", "-", "-", "-", "-", "-"])
            continue
        verdict = " (meets 5 s)" if r["uavs"] == 5 and r["ready_s"] <= TARGET_S else \
            (" (misses 5 s)" if r["uavs"] == 5 else "")
        rows.append([r["net"], r["uavs"], r["method"], f"{r['processes']:.0f}", f"**{r['ready_s']:.2f} s**{verdict}",
                     ", ".join(f"{v:.1f}" for v in r["ready_all"]),
                     "-" if r["workers_started_s"] is None else f"{r['workers_started_s']:.1f} s",
                     "-" if r["method"] == "spawn" or r["vs_spawn"] is None else f"{r['vs_spawn']:.2f}x faster",
                     f"{r['pss_per_uav'] / 2**20:.0f} MB"
                     + ("" if r["method"] == "spawn" or r["pss_vs_spawn"] is None else f" ({r['pss_vs_spawn']:.1f}x less)"),
                     f"{r['coordinator_pss'] / 2**20:.0f} MB"])
    text = ("Time from typing `splitinfer launch --net NET --uavs N --grid GxG --planner greedy --start-method M` "
            "to its \"swarm ready\" line (every worker started, matched and configured; the launch's own imports "
            "included), median of the runs; then the run is interrupted. \"coordinator ready\": when the "
            "coordinator had its net, costs and images and began waiting for workers. PSS (proportional set "
            "size: pages shared copy-on-write are divided among their sharers) of all worker processes and the "
            "fork server at the ready line, per UAV; the coordinator's own PSS apart. Worker grouping automatic "
            "(`devices.grouping.plan_groups`). Runs alternate between the start methods. "
            f"Other jobs may have shared the machine ({load}).\n\n")
    text += table(["net", "UAVs", "start", "processes", "ready (median)", "runs (s)", "coordinator ready",
                   "vs spawn", "PSS per UAV", "coordinator PSS"], rows)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="5,20,50", help="LeNet swarm sizes")
    ap.add_argument("--nets", default="lenet,alexnet", help="nets at 5 UAVs (the larger sizes run LeNet)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration at 5 UAVs (1 beyond)")
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds a launch may take to be ready")
    ap.add_argument("--out", type=Path, help="write every run as JSON")
    ap.add_argument("--no-results", action="store_true", help="do not rewrite benchmarks/RESULTS.md")
    args = ap.parse_args()
    from benchmarks._results import load_average, update_section

    plan = []
    for n in (int(x) for x in args.sizes.split(",")):
        for net in (args.nets.split(",") if n == 5 else ["lenet"]):
            plan += [(net, n)] * (args.repeats if n <= 5 else 1)
    rows = []
    for net, n in plan:
        for method in METHODS:
            row = run_once(net, n, method, args.timeout)
            rows.append(row)
            print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()
                              if k != "command"}), file=sys.stderr, flush=True)
    summary = summarize(rows)
    load = load_average()
    for r in summary:
        if not r.get("runs"):
            print(f"{r['net']:7s} {r['uavs']:3d} UAVs {r['method']:5s}: failed: {r['error']}")
            continue
        print(f"{r['net']:7s} {r['uavs']:3d} UAVs {r['method']:5s} {r['processes']:3.0f} procs: ready {r['ready_s']:.2f} s "
              f"({r['ready_all']}), PSS {r['pss_per_uav'] / 2**20:.0f} MB/UAV"
              + (f", {r['vs_spawn']:.2f}x faster, {r['pss_vs_spawn']:.1f}x less memory than spawn"
                 if r["vs_spawn"] and r["method"] != "spawn" else ""))
    if args.out:
        args.out.write_text(json.dumps({"runs": rows, "summary": summary}, indent=1))
    if not args.no_results:
        update_section("startup", markdown(summary, load))
    return 0


if __name__ == "__main__":
    sys.exit(main())
