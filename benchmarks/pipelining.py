"""Pipelining: offline AlexNet over 5 native workers against the unsplit model, in one run.

Every request of the slot is issued at once (Offline) to a 5-UAV ``--backend native`` swarm (no
throttle, no pacing: the host's own speed); throughput is completed requests over the span
from the first capture sent to the last decision (the slot's set-up, loading every layer's
weights, is not counted). 240 requests by default: Offline measures a steady throughput, and in
a slot of 60 the pipeline's fill (the first request finds every stage cold and the coordinator
still issuing) and drain were 5-8 % of the span here; the "middle half" column shows the rate
with both left out. Measured side by side, each in a process of its own, ``--repeats`` times in
turn, medians quoted. Every run sits between two unsplit runs and its ratio is to their mean:
this host's speed drifts by 10-30 % within a minute (AlexNet, one thread: 37-57 requests/s in
one afternoon), more than the effects measured, and a ratio to a median taken minutes apart
carried that drift into it.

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

    python benchmarks/pipelining.py                              # about 4 minutes here
    python benchmarks/pipelining.py --requests 8 --repeats 1 --no-results   # a smoke run
    python benchmarks/pipelining.py --from run.json              # the section from an earlier --out

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

NET = "alexnet"
UAVS = 5
TARGET = 1.5
#: requests an unsplit loop times (it has no fill or drain: more would only take longer)
UNSPLIT_REQUESTS = 60
PAIR = "2 unsplit processes at once"


def layer_times(seed: int, passes: int) -> list[float]:
    """Median single-thread seconds of each paper layer of the net on this host."""
    import torch

    from splitinfer.images import image_set
    from splitinfer.nets import build_split_net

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


class PipelinePlanner:
    """Stage ``s`` (its layers) of every request on UAV ``STAGE_UAVS[s]``; with ``AT_CAMERA``
    the first stage runs on the request's own camera UAV (no image hop), or on the next UAV
    when the camera is a later stage's.

    Registered for the benchmark's own swarm run only (:func:`swarm`); it is a fixed plan, not
    a planner anyone should launch with."""

    name = "pipeline"
    STAGES: list[list[int]] = []
    STAGE_UAVS: list[int] = []
    AT_CAMERA = False

    def __init__(self, scenario, seed=None, **_kw) -> None:
        self.scenario = scenario

    def route(self, source: int, uavs: int) -> tuple[int, ...]:
        owners = list(self.STAGE_UAVS)
        if self.AT_CAMERA:
            first = source
            while first in owners[1:]:
                first = (first + 1) % uavs
            owners[0] = first
        route = [0] * sum(len(s) for s in self.STAGES)
        for stage, uav in zip(self.STAGES, owners):
            for j in stage:
                route[j - 1] = uav
        return tuple(route)

    def plan(self, state):
        from splitinfer.plan import SlotPlan

        routes = {r.request_id: self.route(r.source, len(state.uavs)) for r in state.requests}
        return SlotPlan(state.positions(), routes, planner=self.name)


def swarm(requests: int, seed: int, planner: str, stages: list[list[int]] | None, at_camera: bool = False) -> dict:
    """One offline slot of ``requests`` on a native 5-UAV swarm; throughput and what limited it."""
    from splitinfer.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    if stages:
        import pipelining
        from planner import registry

        # the UAVs with the most memory hold the stages (the last holds fc1-fc3: 234 MB)
        kinds = resolve_scenario("default", overrides={"net": NET, "uavs": UAVS, "seed": seed}).device_kinds()
        order = sorted(range(UAVS), key=lambda u: (-kinds[u].memory_bytes, u))
        pipelining.PipelinePlanner.STAGES = stages
        # the last stages on the UAVs with the most memory, the first (when at the camera) anywhere
        pipelining.PipelinePlanner.STAGE_UAVS = order[:len(stages)][::-1]
        pipelining.PipelinePlanner.AT_CAMERA = at_camera
        registry.PLANNERS["pipeline"] = "pipelining:PipelinePlanner"
        planner = "pipeline"
    # one slot of 1 ms: every request is issued at its start (offset i * slot / n), as Offline does
    scenario = resolve_scenario("default", overrides={"net": NET, "uavs": UAVS, "requests": requests, "slots": 1,
                                                      "slot_s": 1e-3, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner=planner, swarm=f"bench-pipe-{os.getpid()}",
                                     backend="native"))
    done = [r for r in result.records if r.status == "completed"]
    first = min(r.issued_s for r in done)
    span = max(r.issued_s + r.e2e_s for r in done) - first
    busy: dict[int, float] = {}
    real: dict[int, float] = {}
    for r in done:
        for h in r.hops:
            if h["k"] == "cpu":
                busy[h["uav"]] = busy.get(h["uav"], 0.0) + h["end"] - h["start"]
                real[h["uav"]] = real.get(h["uav"], 0.0) + h.get("real_s", 0.0)
    hops = [sum(1 for h in r.hops if h["k"] == "tx") for r in done]
    # the middle half of the completions: the rate with the pipeline's fill and drain left out
    ends = sorted(r.issued_s + r.e2e_s for r in done)
    q1, q3 = (len(ends) - 1) // 4, 3 * (len(ends) - 1) // 4
    middle = (q3 - q1) / (ends[q3] - ends[q1]) if q3 > q1 and ends[q3] > ends[q1] else None
    return {"planner": planner, "requests": requests, "completed": len(done), "span_s": span,
            "per_s": len(done) / span, "middle_per_s": middle, "matches_reference": result.summary["matches_reference"],
            "uavs_computing": len(busy), "busiest_share": max(busy.values()) / span if busy else None,
            "layers_at_once": sum(busy.values()) / span, "layer_s_per_request": sum(real.values()) / len(done),
            "hops_per_request": statistics.median(hops) if hops else 0}


def unsplit(requests: int, seed: int, wait: bool = False) -> dict:
    """The whole model, one process, one thread: requests one after another (``wait``: after
    the warm-up, say ``ready`` and start on the next line of stdin, so two such loops overlap)."""
    import torch

    from splitinfer.images import image_set
    from splitinfer.nets import build_split_net

    torch.set_num_threads(1)
    images = image_set(NET, seed, None).images
    net = build_split_net(NET, seed, None)
    with torch.inference_mode():
        net.reference(images[0])
        if wait:
            print("ready", flush=True)
            sys.stdin.readline()
        t0 = time.perf_counter()
        for k in range(requests):
            net.reference(images[k % len(images)])
        s = (time.perf_counter() - t0) / requests
    return {"per_s": 1 / s, "s_per_request": s}


def pair(requests: int, seed: int) -> dict:
    """Two unsplit processes started together; their throughputs summed (each times its own loop)."""
    procs = [subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--unsplit", str(requests),
                               "--seed", str(seed), "--wait"], stdout=subprocess.PIPE, stdin=subprocess.PIPE,
                              text=True, cwd=HERE.parent)
             for _ in range(2)]
    for p in procs:  # both loaded and warm before either starts its loop
        p.stdout.readline()
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    rows = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit("pipelining: an unsplit process failed")
    return {"per_s": sum(r["per_s"] for r in rows)}


def _fresh(argv: list[str]) -> dict:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv], capture_output=True, text=True,
                         cwd=HERE.parent)
    if out.returncode:
        raise SystemExit(f"pipelining: {' '.join(argv)} failed: {out.stderr.strip()[-600:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _ratios(runs: list[dict], base: float) -> list[float]:
    """The runs' ratios to the unsplit runs around each (files from before: to the unsplit median)."""
    return [x["ratio"] if "ratio" in x else x["per_s"] / base for x in runs]


def _ratio(runs: list[dict], base: float) -> float:
    return statistics.median(_ratios(runs, base))


def _ratio_cell(runs: list[dict], base: float, bold: bool = True) -> str:
    ratios = _ratios(runs, base)
    cell = f"**{statistics.median(ratios):.2f}x**" if bold else f"{statistics.median(ratios):.2f}x"
    return cell + (f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else "")


def markdown(res: dict) -> str:
    from _results import table

    base = res["unsplit"]
    pair = res.get("pair_ratio", res["pair"] / base)
    pair_cell = _ratio_cell(res["pair_runs"], base, bold=False) if "pair_ratio" in res else f"{pair:.2f}x"
    rows = [["unsplit, 1 process, 1 thread", f"{base:.1f}", "1.00x", "-", "-", "-", "-", "-"],
            ["2 unsplit processes at once (the cores' ceiling for two independent loops)", f"{res['pair']:.1f}",
             pair_cell, "-", "-", "-", "-", "-"]]
    for name, runs in res["swarms"].items():
        r = runs[0]
        middle = [x["middle_per_s"] for x in runs if x.get("middle_per_s")]
        rows.append([name, f"{statistics.median(x['per_s'] for x in runs):.1f}", _ratio_cell(runs, base),
                     f"{statistics.median(middle):.1f}" if middle else "-", f"{r['completed']}/{r['requests']}",
                     r["uavs_computing"], f"{statistics.median(x['layers_at_once'] for x in runs):.2f}",
                     f"{r['hops_per_request']:.0f}"])
    times = ", ".join(f"{t * 1e3:.1f}" for t in res["layer_times"])
    bracketed = "pair_ratio" in res
    text = (f"Offline AlexNet, {res['requests']} requests at once over {UAVS} `--backend native` workers, "
            f"requests per second (first capture to last decision), median of {res['repeats']} runs taken in turn, "
            f"each in a fresh process, against the unsplit model in one process with one thread measured in the "
            f"same run" + ("; each run's ratio is to the mean of the unsplit runs just before and after it (this "
                           "host's speed drifts by 10-30 % within a minute), the ratio column their median"
                           if bracketed else "") +
            f". \"Middle half\": the rate between the first and the third quartile of the completions, the "
            f"pipeline's fill and drain left out. Single-thread time per paper layer on this host (ms): {times}.\n\n")
    text += table(["configuration", "requests/s", "vs unsplit (target 1.5x; range)", "middle half, requests/s", "completed",
                   "UAVs computing", "layers computing at once", "hops a request"], rows)
    best = max(res["swarms"], key=lambda n: _ratio(res["swarms"][n], base))
    ratio = _ratio(res["swarms"][best], base)
    text += (f"\nBest: {best}, **{ratio:.2f}x** the unsplit model "
             f"({'meets' if ratio >= TARGET else 'misses'} the {TARGET}x target; two independent unsplit "
             f"processes reach {pair:.2f}x on these cores).\n")
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--planner", default="static", help="the planner whose plan is measured beside the pipeline")
    ap.add_argument("--stages", default="2,3,2c", help="pipeline stage counts to measure; a 'c': the first "
                    "stage on each request's camera UAV")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--from", dest="from_file", type=Path, help="render the section from an earlier --out file")
    ap.add_argument("--no-results", action="store_true")
    ap.add_argument("--unsplit", type=int, help=argparse.SUPPRESS)  # internal: the unsplit run, as JSON
    ap.add_argument("--wait", action="store_true", help=argparse.SUPPRESS)  # internal: --unsplit waits for "go"
    ap.add_argument("--swarm", help=argparse.SUPPRESS)  # internal: planner name or stages JSON, as JSON
    args = ap.parse_args()
    if args.unsplit:
        print(json.dumps(unsplit(args.unsplit, args.seed, args.wait)))
        return 0
    if args.swarm:
        spec = json.loads(args.swarm) if args.swarm.startswith("{") else None
        print(json.dumps(swarm(args.requests, args.seed, args.swarm if spec is None else "",
                               spec and spec["stages"], bool(spec and spec["at_camera"]))))
        return 0
    from _results import Measurement, stamp, update_section

    if args.from_file:  # the figures of that run, stamped with the load it recorded; labels as this version writes them
        res = json.loads(args.from_file.read_text())
        if not isinstance(res.get("measured"), dict):
            raise SystemExit(f"pipelining: {args.from_file} holds no record of its measuring run (when, at what "
                             "load); measure again with --out")
        res["swarms"] = {name.replace(" | ", " / "): runs for name, runs in res["swarms"].items()}
        if args.no_results:
            print(stamp(measured=[res["measured"]]) + "\n" + markdown(res))
        else:
            update_section("pipelining", markdown(res), measured=[res["measured"]])
        return 0
    measuring = Measurement()
    times = layer_times(args.seed, 10)
    configs = {f"{args.planner} planner's plan": args.planner}
    for spec in (x for x in args.stages.split(",") if x):
        at_camera = spec.endswith("c")
        stages = balanced_stages(times, int(spec.rstrip("c")))
        label = " / ".join(f"{s[0]}-{s[-1]}" if len(s) > 1 else str(s[0]) for s in stages)
        name = f"host-balanced pipeline, {len(stages)} stages (layers {label})" + \
            (", the first on each request's camera UAV" if at_camera else "")
        configs[name] = json.dumps({"stages": stages, "at_camera": at_camera})
    common = ["--requests", str(args.requests), "--seed", str(args.seed)]
    loop = ["--unsplit", str(min(args.requests, UNSPLIT_REQUESTS)), "--seed", str(args.seed)]
    base, pairs, swarms = [], [], {name: [] for name in configs}
    # every run between two unsplit runs, its ratio against their mean: the host's speed drifts
    # by 10-30 % over a minute here, more than the effects measured
    for rep in range(args.repeats):
        before = _fresh(loop)["per_s"]
        base.append(before)
        for name, spec in [(PAIR, None), *configs.items()]:
            row = pair(min(args.requests, UNSPLIT_REQUESTS), args.seed) if spec is None \
                else _fresh(["--swarm", spec, *common])
            after = _fresh(loop)["per_s"]
            base.append(after)
            row["unsplit_around"] = [before, after]
            row["ratio"] = row["per_s"] / ((before + after) / 2)
            before = after
            (pairs if spec is None else swarms[name]).append(row)
            what = f" ({row['completed']}/{row['requests']}, {row['layers_at_once']:.2f} layers at once, busiest " \
                f"UAV {row['busiest_share']:.0%})" if spec else ""
            print(f"[{rep + 1}/{args.repeats}] {name}: {row['per_s']:.1f}/s = {row['ratio']:.2f}x the unsplit runs "
                  f"around it{what}", flush=True)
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
