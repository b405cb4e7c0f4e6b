"""The performance benchmarks in one go, each writing its own RESULTS.md section.

Runs, one after another (never two at once: they time the machine), with budgets that fit about
20 minutes on 2 cores: ``startup`` (5/20/50 LeNet UAVs and 5 AlexNet UAVs, fork vs spawn),
``hop_overhead`` (per-hop ladder for LeNet, AlexNet, VGG16 sizes), ``pipelining`` (offline
AlexNet over 5 native workers against the unsplit model), ``scale`` (launch at 20 and 50
UAVs, bench at 20), ``training_speed`` (steps/s and time to plateau, about 2 minutes a net)
and ``peak_fidelity`` (fidelity at ``bench --find-peak``, about 6 minutes), in that order of
priority; ``planner_cost`` (about 5 minutes) only when named; ``--only`` picks some. Each runs
as ``python -m benchmarks.NAME`` from the checkout's root.

    python -m benchmarks.perf_suite                      # everything, results into RESULTS.md
    python -m benchmarks.perf_suite --only startup,hop_overhead
    python -m benchmarks.perf_suite --smoke              # tiny budgets, RESULTS.md untouched (a check)

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

#: the checkout's root, where ``python -m benchmarks.NAME`` finds the package
ROOT = Path(__file__).resolve().parents[1]

#: module of benchmarks/ -> (arguments for the real run, arguments for a smoke run)
PLAN = {
    "startup": (["--repeats", "3"], ["--sizes", "5", "--nets", "lenet", "--repeats", "1"]),
    "hop_overhead": (["--nets", "lenet:30,alexnet:12,vgg16:12", "--rounds", "2"], ["--nets", "lenet:6", "--repeats", "3"]),
    "pipelining": (["--requests", "240", "--repeats", "3"], ["--requests", "6", "--repeats", "1", "--stages", "2"]),
    "scale": ([], ["--sizes", "6:3", "--bench", "6:3", "--bench-requests", "10", "--requests", "12", "--slots", "2"]),
    "training_speed": (["--seconds", "2", "--learn-steps", "4096", "--max-seconds", "90"],
                       ["--nets", "lenet", "--seconds", "0.5", "--learn-steps", "256", "--max-steps", "4096"]),
    "peak_fidelity": ([], ["--nets", "lenet", "--slots", "2", "--repeats", "1", "--dilations", "auto"]),
    "planner_cost": (["--budget", "10", "--repeats", "3"], ["--planners", "greedy", "--repeats", "1"]),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", help=f"comma-separated, from {','.join(PLAN)}")
    ap.add_argument("--smoke", action="store_true", help="tiny budgets; RESULTS.md is not written")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else [n for n in PLAN if n != "planner_cost"]
    unknown = [n for n in names if n not in PLAN]
    if unknown:
        print(f"perf_suite: unknown benchmark {unknown[0]!r}; choose from {', '.join(PLAN)}", file=sys.stderr)
        return 2
    failed = []
    for name in names:
        real, smoke = PLAN[name]
        cmd = [sys.executable, "-m", f"benchmarks.{name}", *(smoke + ["--no-results"] if args.smoke else real)]
        print(f"== {name}: python {' '.join(cmd[1:])}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call(cmd, cwd=ROOT)
        print(f"== {name}: exit {rc} after {time.monotonic() - t0:.0f} s", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print(f"perf_suite: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
