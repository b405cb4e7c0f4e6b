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
than the effects measured: a ratio to loops taken a minute away (each run in a fresh process,
as this script did before) carried that drift into it.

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

    python benchmarks/pipelining.py                              # about 3 minutes here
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
import tempfile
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
#: what starts an answer line of a serving process
ANSWER = "@pipelining "


def layer_times(seed: int, passes: int) -> list[float]:
    """Median single-thread seconds of each paper layer of the net on this host."""
    import torch

    from splitinfer.core.images import image_set
    from splitinfer.core.nets import build_split_net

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
    """Stage ``s`` (its layers) of every request on UAV ``stage_uavs[s]``; with ``at_camera``
    the first stage runs on the request's own camera UAV (no image hop), or on the next UAV
    when the camera is a later stage's.

    The benchmark's own fixed plan, handed to the swarm's sessions (:func:`serve_swarm`); not a
    planner anyone should launch with."""

    name = "pipeline"

    def __init__(self, stages: list[list[int]], stage_uavs: list[int], at_camera: bool) -> None:
        self.stages, self.stage_uavs, self.at_camera = stages, stage_uavs, at_camera

    def route(self, source: int, uavs: int) -> tuple[int, ...]:
        owners = list(self.stage_uavs)
        if self.at_camera:
            first = source
            while first in owners[1:]:
                first = (first + 1) % uavs
            owners[0] = first
        route = [0] * sum(len(s) for s in self.stages)
        for stage, uav in zip(self.stages, owners):
            for j in stage:
                route[j - 1] = uav
        return tuple(route)

    def plan(self, state):
        from splitinfer.core.plan import SlotPlan

        routes = {r.request_id: self.route(r.source, len(state.uavs)) for r in state.requests}
        return SlotPlan(state.positions(), routes, planner=self.name)


def _scenario(requests: int, seed: int):
    from splitinfer.core.config import resolve_scenario

    # one slot of 1 ms: every request is issued at its start (offset i * slot / n), as Offline does
    return resolve_scenario("default", overrides={"net": NET, "uavs": UAVS, "requests": requests, "slots": 1,
                                                  "slot_s": 1e-3, "seed": seed})


def _planner(spec: dict, scenario):
    """The planner a configuration names: ``{"planner": name}`` or ``{"stages": ..., "at_camera": ...}``."""
    from planner.registry import make_planner

    if "planner" in spec:
        return make_planner(spec["planner"], scenario)
    # the UAVs with the most memory hold the stages, the last (fc1-fc3: 234 MB) the most
    kinds = scenario.device_kinds()
    order = sorted(range(UAVS), key=lambda u: (-kinds[u].memory_bytes, u))
    return PipelinePlanner(spec["stages"], order[:len(spec["stages"])][::-1], bool(spec["at_camera"]))


def _row(result, requests: int, planner: str) -> dict:
    """Throughput of one offline session and what limited it."""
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


def _say(obj) -> None:
    """One answer to the driving process, on a line of its own told apart from anything else printed."""
    print(ANSWER + json.dumps(obj), flush=True)


def serve_swarm(requests: int, seed: int, configs: dict[str, dict]) -> None:
    """A native 5-UAV swarm opened once; each line on stdin names a configuration, and one
    offline session of ``requests`` runs with its plan (the workers reset first): its row is the answer."""
    from splitinfer.runtime.coordinator import Coordinator, LaunchConfig
    from splitinfer.core.workload import make_workload

    scenario = _scenario(requests, seed)
    planners = {name: _planner(spec, scenario) for name, spec in configs.items()}
    c = Coordinator(LaunchConfig(scenario, swarm=f"bench-pipe-{os.getpid()}", backend="native")).open()
    try:
        _say("ready")
        for line in sys.stdin:
            planner = planners[line.strip()]
            result = c.session(planner, make_workload(scenario, len(c.images)), scenario=scenario)
            _say(_row(result, requests, planner.name))
    finally:
        c.close()


def serve_unsplit(requests: int, seed: int) -> None:
    """The whole model, one process, one thread; for each line on stdin one untimed request, then
    ``requests`` one after another, timed: the answer."""
    import torch

    from splitinfer.core.images import image_set
    from splitinfer.core.nets import build_split_net

    torch.set_num_threads(1)
    images = image_set(NET, seed, None).images
    net = build_split_net(NET, seed, None)
    with torch.inference_mode():
        net.reference(images[0])
        _say("ready")
        for _line in sys.stdin:
            net.reference(images[0])
            t0 = time.perf_counter()
            for k in range(requests):
                net.reference(images[k % len(images)])
            s = (time.perf_counter() - t0) / requests
            _say({"per_s": 1 / s, "s_per_request": s})


class Served:
    """A process of this script in one of its serving modes, asked a line at a time."""

    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), *argv], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.err, text=True, cwd=HERE.parent)

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def answer(self):
        for line in self.proc.stdout:
            if line.startswith(ANSWER):
                return json.loads(line[len(ANSWER):])
        self.err.seek(0)
        raise SystemExit(f"pipelining: {self.argv[0]} ended: {self.err.read().strip()[-600:]}")

    def ask(self, line: str):
        self.send(line)
        return self.answer()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.err.close()


def measure(args, configs: dict[str, dict]) -> tuple[list[float], list[dict], dict[str, list[dict]]]:
    """``--repeats`` rounds, each: an unsplit loop, then every configuration (two unsplit loops at
    once, then each swarm configuration) followed by an unsplit loop; a run's ratio is to the
    mean of the unsplit loops just before and after it."""
    loops = min(args.requests, UNSPLIT_REQUESTS)
    unsplit = [Served(["--serve-unsplit", str(loops), "--seed", str(args.seed)]) for _ in range(2)]
    swarm = Served(["--serve-swarm", json.dumps(configs), "--requests", str(args.requests), "--seed", str(args.seed)])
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


def _ratios(runs: list[dict], base: float) -> list[float]:
    """The runs' ratios to the unsplit runs around each (files from before: to the unsplit median)."""
    return [x["ratio"] if "ratio" in x else x["per_s"] / base for x in runs]


def _ratio(runs: list[dict], base: float) -> float:
    return statistics.median(_ratios(runs, base))


def _ratio_cell(runs: list[dict], base: float, bold: bool = True) -> str:
    ratios = _ratios(runs, base)
    cell = f"**{statistics.median(ratios):.2f}x**" if bold else f"{statistics.median(ratios):.2f}x"
    return cell + (f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else "")


def pooled(saved: list[dict]) -> dict:
    """One result from several runs' --out files: their rounds together, medians taken over all
    (the layer times, and so the stage labels, of the first; a configuration any run lacks is left out)."""
    if len(saved) == 1:
        return saved[0]
    if len({r["requests"] for r in saved}) > 1:
        raise SystemExit("pipelining: --from files with different --requests cannot be pooled")
    names = [n for n in saved[0]["swarms"] if all(n in r["swarms"] for r in saved)]
    base = [x for r in saved for x in r.get("unsplit_runs", [r["unsplit"]])]
    pairs = [x for r in saved for x in r["pair_runs"]]
    res = {**saved[0], "repeats": sum(r["repeats"] for r in saved), "unsplit": statistics.median(base),
           "unsplit_runs": base, "pair_runs": pairs,
           "swarms": {n: [x for r in saved for x in r["swarms"][n]] for n in names}}
    if all(isinstance(x, dict) for x in pairs):
        res["pair"] = statistics.median(x["per_s"] for x in pairs)
        if all("ratio" in x for x in pairs):
            res["pair_ratio"] = statistics.median(x["ratio"] for x in pairs)
    else:
        res["pair"] = statistics.median(x if not isinstance(x, dict) else x["per_s"] for x in pairs)
        res.pop("pair_ratio", None)
    return res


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
        # over every run, not the first: a request that failed, or whose logits differ, in any run shows
        done = f"{sum(x['completed'] for x in runs)}/{sum(x['requests'] for x in runs)}"
        if all("matches_reference" in x for x in runs):
            done += f" ({sum(x['matches_reference'] for x in runs)} bitwise)"
        rows.append([name, f"{statistics.median(x['per_s'] for x in runs):.1f}", _ratio_cell(runs, base),
                     f"{statistics.median(middle):.1f}" if middle else "-", done,
                     r["uavs_computing"], f"{statistics.median(x['layers_at_once'] for x in runs):.2f}",
                     f"{r['hops_per_request']:.0f}"])
    times = ", ".join(f"{t * 1e3:.1f}" for t in res["layer_times"])
    bracketed = "pair_ratio" in res
    text = (f"Offline AlexNet, {res['requests']} requests at once over {UAVS} `--backend native` workers, "
            f"requests per second (first capture to last decision), median of {res['repeats']} runs taken in turn, "
            f"against the unsplit model in one process with one thread measured in the same run" +
            ("; the swarm opened once, one session a configuration; each session's ratio is to the mean of the "
             "unsplit loops just before and after it (this host's speed drifts by 10-30 % within seconds), the "
             "ratio column their median and range" if bracketed else ", each in a fresh process") +
            f". \"Middle half\": the rate between the first and the third quartile of the completions, the "
            f"pipeline's fill and drain left out. Single-thread time per paper layer on this host (ms): {times}.\n\n")
    text += table(["configuration", "requests/s", "vs unsplit (target 1.5x; range)", "middle half, requests/s", "completed (all runs)",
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
    ap.add_argument("--from", dest="from_file", metavar="JSON,...",
                    help="render the section from earlier --out files (several: their rounds pooled)")
    ap.add_argument("--no-results", action="store_true")
    ap.add_argument("--serve-unsplit", type=int, help=argparse.SUPPRESS)  # internal: unsplit loops on request
    ap.add_argument("--serve-swarm", help=argparse.SUPPRESS)  # internal: the swarm, configurations as JSON
    args = ap.parse_args()
    if args.serve_unsplit:
        serve_unsplit(args.serve_unsplit, args.seed)
        return 0
    if args.serve_swarm:
        serve_swarm(args.requests, args.seed, json.loads(args.serve_swarm))
        return 0
    from _results import Measurement, stamp, update_section

    if args.from_file:  # the figures of those runs, stamped with the loads they recorded; labels as this version writes them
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
