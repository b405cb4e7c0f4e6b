"""Soak: a LeNet swarm serving hundreds of requests while workers are killed and restarted.

Every ``--every`` seconds one UAV (1 .. N-1 in turn; UAV 0 is never touched, so the swarm is
never empty) is killed with SIGKILL and started again ``--restart-after`` seconds later, through
``launch --fault kill:U@S --fault join:U@S+R``. Workers fork from the fork server
(``--start-method fork``), so a restart takes milliseconds instead of a fresh ``import torch``
(15-25 s at load 30, longer than a UAV's turn between kills: no restart ever got back then).
The verdict counts every accepted request: completed, failed (with a reason), lost (no record
at all, or still pending) and duplicated (a second result for a completed request); lost and
duplicated must be 0. It also reports how many kills hit a UAV in the roster (a kill of one
that is not back yet has nothing to detect) and how many of those the coordinator noticed, the
median time to notice, the restarts back in the roster (and the median time from the restart
to the roster), and the requests re-routed / resumed / captured again. Writes its section of
benchmarks/RESULTS.md.

    python -m benchmarks.soak                       # 4 UAVs, 600 requests, 60 slots of 1 s
    python -m benchmarks.soak --requests 300 --slots 30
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


def faults(n_uavs: int, run_s: float, every: float, restart_after: float, first: float) -> list[str]:
    out, t, k = [], first, 0
    while t + restart_after < run_s:
        uav = 1 + k % (n_uavs - 1)
        out += [f"kill:{uav}@{t:g}", f"join:{uav}@{t + restart_after:g}"]
        t += every
        k += 1
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=4)
    ap.add_argument("--requests", type=int, default=600)
    ap.add_argument("--slots", type=int, default=60)
    ap.add_argument("--slot-s", type=float, default=1.0)
    ap.add_argument("--every", type=float, default=6.0, help="seconds between kills")
    ap.add_argument("--restart-after", type=float, default=1.0, help="seconds from a kill to the restart")
    ap.add_argument("--lease", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--start-method", choices=("fork", "spawn"), default="fork")
    ap.add_argument("--no-results", action="store_true", help="do not write benchmarks/RESULTS.md")
    args = ap.parse_args()

    plan = faults(args.uavs, args.slots * args.slot_s, args.every, args.restart_after, first=3.0)
    with tempfile.TemporaryDirectory(prefix="splitinfer-soak-") as tmp:
        out = Path(tmp) / "run.json"
        cmd = [sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", str(args.uavs),
               "--requests", str(args.requests), "--slots", str(args.slots), "--slot-s", str(args.slot_s),
               "--planner", "random", "--seed", str(args.seed), "--lease", str(args.lease),
               "--start-method", args.start_method, "--time-dilation", "1",
               "--set", "channel.bandwidth_hz=5e5", "--record", str(out)]
        for f in plan:
            cmd += ["--fault", f]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        t0 = time.monotonic()
        proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
        wall = time.monotonic() - t0
        if not out.exists():
            print(proc.stderr[-3000:], file=sys.stderr)
            return 2
        run = json.loads(out.read_text())
    reqs = run["requests"]
    s = run["summary"]
    ids = [r["id"] for r in reqs]
    completed = sum(r["status"] == "completed" for r in reqs)
    failed = sum(r["status"] == "failed" for r in reqs)
    lost = args.requests - completed - failed + len(ids) - len(set(ids))  # no record, or never ended
    duplicated = s["recovery"].get("duplicate_results", 0)
    wrong = sum(r["status"] == "completed" and not r["matches_reference"] for r in reqs)
    f = s["faults"]
    kills = [x for x in f["faults"] if x["fault"].startswith("kill") and x["injected_s"] is not None]
    reasons = s.get("failure_reasons", {})
    dropped = sum(int(w.get("duplicate_jobs", 0)) for w in (s.get("workers") or {}).values())
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f} ms"  # noqa: E731
    verdict = "VALID" if lost == 0 and duplicated == 0 and wrong == 0 else "INVALID"
    print("command:", " ".join(cmd[1:]), file=sys.stderr)
    lines = [
        f"{args.requests} LeNet requests on {args.uavs} UAVs ({args.slots} slots of {args.slot_s:g} s, random "
        f"planner, 500 kHz links, F = 1), a UAV killed every {args.every:g} s and restarted {args.restart_after:g} s "
        f"later ({args.start_method}); lease {args.lease:g} s. Wall {wall:.0f} s on a shared machine"
        + (f", at nice {os.nice(0)}." if os.nice(0) else "."),
        "",
        "| completed | failed | lost | duplicated | wrong logits | kills (of a UAV in the roster; noticed) | "
        "median time to detect | restarts back in the roster (median time to it) | "
        "re-routed / resumed / captured again |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {completed} | {failed} | {lost} | {duplicated} | {wrong} | {len(kills)} ({f['detectable']}; "
        f"{f['detected']}) | {ms(f['median_time_to_detect_s'])} | "
        f"{f['joined']} of {f['joins']} ({ms(f['median_time_to_join_s'])}) | "
        f"{s['recovery']['rerouted']} / {s['recovery']['resumed']} / {s['recovery']['restarted']} |",
        "",
        f"Verdict: **{verdict}** (lost and duplicated must be 0; every completed decision equals the unsplit model's).",
        "",
        f"Second copies of a rerouted stage dropped by the UAV that got them (workers that said bye at the end; "
        f"a killed worker's count is lost with it): {dropped}. Duplicated counts results for a request "
        f"already completed (the coordinator keeps the first).",
    ]
    if reasons:
        lines += ["", "Failure reasons: " + "; ".join(f"{n} x {r[:120]}" for r, n in reasons.items())]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_results:
        from benchmarks._results import update_section

        update_section("soak", text)
    return 0 if verdict == "VALID" else 1


if __name__ == "__main__":
    sys.exit(main())
