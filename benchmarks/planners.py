"""The planner table: every planner and its ``+search`` twin on the default and unseen scenarios.

Runs ``splitinfer plan --json`` for each scenario (LeNet, AlexNet, VGG16 with 5 UAVs on the
default grid, then swarms no 5-UAV policy was trained on: other UAV counts, grids, device mixes
and hot cells) and writes one markdown table per scenario to the ``planners`` section of
``benchmarks/RESULTS.md``: mean queued latency, gap to the best known plan and to ``exact``'s
lower bound ("gap exact" where every slot was solved exactly), decision time per slot.
Budgets are counts, so the latencies reproduce on any machine; the times do not.

    python benchmarks/planners.py                    # every scenario (long on VGG16)
    python benchmarks/planners.py --only lenet,unseen-lenet-8
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

SCENARIOS = {
    "lenet": ["--net", "lenet", "--uavs", "5", "--runs", "10"],
    "alexnet": ["--net", "alexnet", "--uavs", "5", "--runs", "3"],
    "vgg16": ["--net", "vgg16", "--uavs", "5", "--runs", "2", "--milp-nodes", "100", "--planners",
              "greedy,greedy+search,random,random+search,static,static+search,ppo-raw,ppo,exact"],
    "unseen-lenet-8": ["--net", "lenet", "--uavs", "8", "--grid", "7x7", "--runs", "10"],
    "unseen-lenet-12": ["--net", "lenet", "--uavs", "12", "--grid", "4x6", "--devices", "rpi-256,rpi-560",
                        "--hot-cells", "3", "--runs", "10"],
    "unseen-alexnet-7": ["--net", "alexnet", "--uavs", "7", "--grid", "6x6", "--devices", "rpi-512,rpi-256",
                         "--hot-cells", "0,35", "--runs", "10"],
}


def run(name: str, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "splitinfer", "plan", *SCENARIOS[name], *extra, "--json"]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=os.environ)
    if out.returncode:
        raise SystemExit(f"{name}: {out.stderr.strip()}")
    doc = json.loads(out.stdout)
    if "exact" in {r["planner"] for r in doc["results"]} and "search" not in {r["planner"] for r in doc["results"]}:
        doc["note"] = "search left out: where exact is bounded its plan is search's"
    doc["wall_s"] = time.perf_counter() - t0
    doc["argv"] = "splitinfer plan " + " ".join(SCENARIOS[name] + extra)
    return doc


def ms(x: float) -> str:
    return f"{x:.0f}" if x >= 100 else f"{x:.3g}"  # never scientific notation


def table(doc: dict) -> str:
    s = doc["scenario"]
    scale, unit = (1e3, "ms") if s["net"] == "lenet" else (1.0, "s")
    gap = "gap to exact" if doc["reference"] == "exact" else "gap to bound"
    lines = [f"`{doc['argv']}` ({s['net']}, {s['uavs']} UAVs, {s['grid']['rows']}x{s['grid']['cols']}, "
             f"devices {','.join(s['devices'])}; {len(doc['seeds'])} runs x {s['slots']} slots)", "",
             f"| planner | mean ({unit}) | gap to best | {gap} | decision ms/slot |", "|---|---|---|---|---|"]
    for r in doc["results"]:
        def pct(x):
            return "-" if x is None else f"{100 * x:+.1f} %"
        lines.append(f"| `{r['planner']}` | {scale * r['mean_s']:.4g} | {pct(r['gap_to_best'])} | "
                     f"{pct(r['gap_to_bound'])} | {ms(r['decision_ms_per_slot'])} |")
    if doc.get("note"):
        lines += ["", doc["note"]]
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--only", default=",".join(SCENARIOS), help="comma-separated scenario names")
    p.add_argument("--extra", default="", help="extra flags for every plan run, e.g. '--planners greedy,ppo'")
    p.add_argument("--json-dir", default=None, help="also keep each run's JSON here")
    p.add_argument("--from-json", action="store_true", help="rebuild the tables from --json-dir without running")
    a = p.parse_args()
    parts = []
    for name in a.only.split(","):
        if a.from_json:
            with open(os.path.join(a.json_dir, f"{name}.json")) as fh:
                doc = json.load(fh)
        else:
            doc = run(name, a.extra.split())
        if a.json_dir and not a.from_json:
            with open(os.path.join(a.json_dir, f"{name}.json"), "w") as fh:
                json.dump(doc, fh, indent=1)
        parts.append(table(doc))
        print(parts[-1], flush=True)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _results import update_section

    update_section("planners", "\n".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
