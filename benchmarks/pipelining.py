"""Pipelining: offline AlexNet over 5 native workers against the unsplit model, in one run.

Every request of the slot is issued at once (Offline) to a 5-UAV ``--backend native`` swarm (no
throttle, no pacing: the host's own speed); throughput is completed requests over the span
from the first capture sent to the last decision (the slot's set-up, loading every layer's
weights, is not counted). 240 requests by default: Offline measures a steady throughput, and in
a slot of 60 the pipeline's fill (the first request finds every stage cold and the coordinator
still issuing) and drain were 5-8 % of the span here; the "middle half" column shows the rate
with both left out. Measured side by side in one run, ``--repeats`` rounds, medians quoted: the
swarm is opened once and serves one offline session per configuration (its workers reset in
between), the unsplit loops run in two processes kept loaded, and every swarm session and
every pair of loops sits between two unsplit loops, its ratio to their mean. This host's speed
drifts by 10-30 % within seconds (AlexNet, one thread: 37-59 requests/s in one afternoon), more
than the effects measured: a ratio to loops taken a minute away (each run in a fresh process)
would carry that drift into it.

- **unsplit**: the whole model in one process with one torch thread, request after request;
- **two unsplit processes at once**: what the two cores give for two independent loops of the
  whole model (memory bandwidth and caches are shared: both stream fc1-fc3's 234 MB of weights
  for every request). Not a bound for a pipeline: its conv stage and fc stage contend in other
  ways. In a scratch loop with nothing between the stages (layers 1-5 and 6-8 in two processes,
  each on its own input) they ran at 1.72-1.78x one whole-model loop, two such loops at 1.69-1.77x;
- **the planner's plan** (``--planner``, default ``static``): the cost model balances the
  emulated devices' multiplications, where AlexNet's fully connected layers are 8 % of the work;
- **host-balanced pipeline**: the layers cut into ``k`` consecutive stages whose single-thread
  times *on this host* (measured first, in this run) are as equal as they can be, one UAV per
  stage, every request along the same route: while one stage computes request n, the next
  computes request n-1. Here fc1-fc3 are about half of the host time (their 234 MB of weights
  are read from memory for every request). ``2c``: the first stage on each request's camera
  UAV, so no 618 kB image crosses between UAVs (about 3 ms of CPU a request: seal, put, open,
  copy, on each side).

    python -m benchmarks.pipelining                              # about 3 minutes here
    python -m benchmarks.pipelining --requests 8 --repeats 1 --no-results   # a smoke run
    python -m benchmarks.pipelining --from run.json              # the section from an earlier --out

The serving processes are :mod:`benchmarks.pipeline_serve`'s, the section
:mod:`benchmarks.pipeline_report`'s. Not a test: the times depend on the host and on what else
runs on it.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from benchmarks.pipeline_report import markdown, pooled
from benchmarks.pipeline_serve import NET, Served

#: requests an unsplit loop times (it has no fill or drain: more would only take longer)
UNSPLIT_REQUESTS = 60
PAIR = "2 unsplit processes at once"


def layer_times(seed: int, passes: int) -> list[float]:
    """Median single-thread seconds of each paper layer of the net on this host."""
    import torch

    from splitinfer.core.images import image_set
    from splitinfer.core.split_net import build_split_net

    net = build_split_net(NET, seed, None)
    x0 = image_set(NET, seed, None).images[0]
    x0 = x0.unsqueeze(0) if x0.dim() == 3 else x0
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    per: list[list[float]] = [[] for _ in net.units]
    try:
        with torch.inference_mode():
            for k in range(passes + 2):
                x = x0
                for j, unit in enumerate(net.units):
                    t0 = time.perf_counter()
                    x = unit(x)
                    if k >= 2:  # warm-up
                        per[j].append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return [statistics.median(p) for p in per]


def balanced_stages(times: list[float], k: int) -> list[list[int]]:
    """Paper layers (1-based) cut into ``k`` consecutive stages, minimising the slowest stage."""
    n = len(times)
    best: tuple[float, list[list[int]]] | None = None

    def cuts(start: int, left: int):
        if left == 1:
            yield [list(range(start, n))]
            return
        for end in range(start + 1, n - left + 2):
            for rest in cuts(end, left - 1):
                yield [list(range(start, end)), *rest]

    for stages in cuts(0, k):
        worst = max(sum(times[j] for j in s) for s in stages)
        if best is None or worst < best[0]:
            best = (worst, stages)
    return [[j + 1 for j in s] for s in best[1]]


def measure(args, configs: dict[str, dict]) -> tuple[list[float], list[dict], dict[str, list[dict]]]:
    """``--repeats`` rounds, each: an unsplit loop, then every configuration (two unsplit loops at
    once, then each swarm configuration) followed by an unsplit loop; a run's ratio is to the
    mean of the unsplit loops just before and after it."""
    loops = min(args.requests, UNSPLIT_REQUESTS)
    unsplit = [Served(["--unsplit", str(loops), "--seed", str(args.seed)]) for _ in range(2)]
    swarm = Served(["--swarm", json.dumps(configs), "--requests", str(args.requests), "--seed", str(args.seed)])
    base, pairs, swarms = [], [], {name: [] for name in configs}
    try:
        for p in (*unsplit, swarm):
            p.answer()  # ready: loaded, warm, the swarm open
        for rep in range(args.repeats):
            before = unsplit[0].ask("go")["per_s"]
            base.append(before)
            for name in [PAIR, *configs]:
                if name == PAIR:  # both loaded and warm, started together, their throughputs summed
                    for p in unsplit:
                        p.send("go")
                    row = {"per_s": sum(p.answer()["per_s"] for p in unsplit)}
                else:
                    row = swarm.ask(name)
                after = unsplit[0].ask("go")["per_s"]
                base.append(after)
                row["unsplit_around"] = [before, after]
                row["ratio"] = row["per_s"] / ((before + after) / 2)
                before = after
                (pairs if name == PAIR else swarms[name]).append(row)
                what = f" ({row['completed']}/{row['requests']}, {row['layers_at_once']:.2f} layers at once, " \
                    f"busiest UAV {row['busiest_share']:.0%})" if name != PAIR else ""
                print(f"[{rep + 1}/{args.repeats}] {name}: {row['per_s']:.1f}/s = {row['ratio']:.2f}x the unsplit "
                      f"loops around it{what}", flush=True)
    finally:
        for p in (swarm, *unsplit):
            p.close()
    return base, pairs, swarms


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--planner", default="static", help="the planner whose plan is measured beside the pipeline")
    ap.add_argument("--stages", default="2,3,2c", help="pipeline stage counts to measure; a 'c': the first "
                    "stage on each request's camera UAV")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--from", dest="from_file", metavar="JSON,...",
                    help="render the section from earlier --out files (several: their rounds pooled)")
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from benchmarks._results import Measurement, stamp, update_section

    if args.from_file:  # the figures of those runs, stamped with the loads they recorded; labels with ' / ' between stages
        files = [Path(f) for f in args.from_file.split(",") if f]
        saved = [json.loads(f.read_text()) for f in files]
        for f, res in zip(files, saved):
            if not isinstance(res.get("measured"), dict):
                raise SystemExit(f"pipelining: {f} holds no record of its measuring run (when, at what load); "
                                 "measure again with --out")
            res["swarms"] = {name.replace(" | ", " / "): runs for name, runs in res["swarms"].items()}
        res = pooled(saved)
        measured = [r["measured"] for r in saved]
        if args.no_results:
            print(stamp(measured=measured) + "\n" + markdown(res))
        else:
            update_section("pipelining", markdown(res), measured=measured)
        return 0
    measuring = Measurement()
    times = layer_times(args.seed, 10)
    configs = {f"{args.planner} planner's plan": {"planner": args.planner}}
    for spec in (x for x in args.stages.split(",") if x):
        at_camera = spec.endswith("c")
        stages = balanced_stages(times, int(spec.rstrip("c")))
        label = " / ".join(f"{s[0]}-{s[-1]}" if len(s) > 1 else str(s[0]) for s in stages)
        name = f"host-balanced pipeline, {len(stages)} stages (layers {label})" + \
            (", the first on each request's camera UAV" if at_camera else "")
        configs[name] = {"stages": stages, "at_camera": at_camera}
    base, pairs, swarms = measure(args, configs)
    res = {"measured": measuring.stop(), "requests": args.requests,
           "repeats": args.repeats, "layer_times": times,
           "unsplit": statistics.median(base), "pair": statistics.median(x["per_s"] for x in pairs),
           "pair_ratio": statistics.median(x["ratio"] for x in pairs),
           "swarms": swarms, "unsplit_runs": base, "pair_runs": pairs}
    for name, runs in swarms.items():
        print(f"{name}: {statistics.median(x['per_s'] for x in runs):.1f}/s, "
              f"{statistics.median(x['ratio'] for x in runs):.2f}x unsplit; two unsplit at once "
              f"{res['pair_ratio']:.2f}x", flush=True)
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    if not args.no_results:
        update_section("pipelining", markdown(res), measured=[res["measured"]])
    return 0


if __name__ == "__main__":
    sys.exit(main())
