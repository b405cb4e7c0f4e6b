"""Every benchmark of the performance issue in one go, each writing its own RESULTS.md section.

Runs, one after another (never two at once: they time the machine), with budgets that fit about
20 minutes on 2 cores: ``startup.py`` (5/20/50 LeNet UAVs and 5 AlexNet UAVs, fork vs spawn),
``hop_overhead.py`` (per-hop ladder for LeNet, AlexNet, VGG16 sizes), ``pipelining.py`` (offline
AlexNet over 5 native workers against the unsplit model), ``scale.py`` (launch at 20 and 50
UAVs, bench at 20), ``training_speed.py`` (steps/s and time to plateau, about 2 minutes a net)
and ``peak_fidelity.py`` (fidelity at ``bench --find-peak``, about 6 minutes), in that order of
priority; ``planner_cost.py`` (about 5 minutes) only when named; ``--only`` picks some.

    python benchmarks/issue12.py                         # everything, results into RESULTS.md
    python benchmarks/issue12.py --only startup,hop_overhead
    python benchmarks/issue12.py --smoke                 # tiny budgets, RESULTS.md untouched (a check)

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: script -> (arguments for the real run, arguments for a smoke run)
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
        print(f"issue12: unknown benchmark {unknown[0]!r}; choose from {', '.join(PLAN)}", file=sys.stderr)
        return 2
    failed = []
    for name in names:
        real, smoke = PLAN[name]
        cmd = [sys.executable, str(HERE / f"{name}.py"), *(smoke + ["--no-results"] if args.smoke else real)]
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call(cmd)
        print(f"== {name}: exit {rc} after {time.monotonic() - t0:.0f} s", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print(f"issue12: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
