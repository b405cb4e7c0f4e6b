"""The serving processes of :mod:`benchmarks.pipelining` and the driver's side of their protocol.

``python -m benchmarks.pipeline_serve --swarm CONFIGS`` opens a native 5-UAV swarm and, per line
on stdin naming a configuration, runs one offline session with its plan; ``--unsplit N`` loads
the whole model in one thread and, per line, times N requests. Each answers one line starting
with :data:`ANSWER`. :class:`Served` starts one and asks it a line at a time.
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

NET = "alexnet"
UAVS = 5
#: what starts an answer line of a serving process
ANSWER = "@pipelining "
#: the checkout's root, where ``python -m benchmarks.pipeline_serve`` finds the package
ROOT = Path(__file__).resolve().parents[1]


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


def scenario(requests: int, seed: int):
    from splitinfer.core.config import resolve_scenario

    # one slot of 1 ms: every request is issued at its start (offset i * slot / n), as Offline does
    return resolve_scenario("default", overrides={"net": NET, "uavs": UAVS, "requests": requests, "slots": 1,
                                                  "slot_s": 1e-3, "seed": seed})


def planner_for(spec: dict, scenario):
    """The planner a configuration names: ``{"planner": name}`` or ``{"stages": ..., "at_camera": ...}``."""
    from planner.planners.registry import make_planner

    if "planner" in spec:
        return make_planner(spec["planner"], scenario)
    # the UAVs with the most memory hold the stages, the last (fc1-fc3: 234 MB) the most
    kinds = scenario.device_kinds()
    order = sorted(range(UAVS), key=lambda u: (-kinds[u].memory_bytes, u))
    return PipelinePlanner(spec["stages"], order[:len(spec["stages"])][::-1], bool(spec["at_camera"]))


def session_row(result, requests: int, planner: str) -> dict:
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


def say(obj) -> None:
    """One answer to the driving process, on a line of its own told apart from anything else printed."""
    print(ANSWER + json.dumps(obj), flush=True)


def serve_swarm(requests: int, seed: int, configs: dict[str, dict]) -> None:
    """A native 5-UAV swarm opened once; each line on stdin names a configuration, and one
    offline session of ``requests`` runs with its plan (the workers reset first): its row is the answer."""
    from splitinfer.runtime.coordinator import Coordinator, LaunchConfig
    from splitinfer.core.workload import make_workload

    s = scenario(requests, seed)
    planners = {name: planner_for(spec, s) for name, spec in configs.items()}
    c = Coordinator(LaunchConfig(s, swarm=f"bench-pipe-{os.getpid()}", backend="native")).open()
    try:
        say("ready")
        for line in sys.stdin:
            planner = planners[line.strip()]
            result = c.session(planner, make_workload(s, len(c.images)), scenario=s)
            say(session_row(result, requests, planner.name))
    finally:
        c.close()


def serve_unsplit(requests: int, seed: int) -> None:
    """The whole model, one process, one thread; for each line on stdin one untimed request, then
    ``requests`` one after another, timed: the answer."""
    import torch

    from splitinfer.core.images import image_set
    from splitinfer.core.split_net import build_split_net

    torch.set_num_threads(1)
    images = image_set(NET, seed, None).images
    net = build_split_net(NET, seed, None)
    with torch.inference_mode():
        net.reference(images[0])
        say("ready")
        for _line in sys.stdin:
            net.reference(images[0])
            t0 = time.perf_counter()
            for k in range(requests):
                net.reference(images[k % len(images)])
            s = (time.perf_counter() - t0) / requests
            say({"per_s": 1 / s, "s_per_request": s})


class Served:
    """A serving process (this module run with ``--swarm`` or ``--unsplit``), asked a line at a time."""

    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen([sys.executable, "-m", "benchmarks.pipeline_serve", *argv], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.err, text=True, cwd=ROOT)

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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--unsplit", type=int, metavar="N", help="serve unsplit loops of N requests")
    ap.add_argument("--swarm", metavar="CONFIGS", help="serve the swarm's sessions; the configurations as JSON")
    ap.add_argument("--requests", type=int, default=240, help="requests of a swarm session")
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args()
    if args.unsplit:
        serve_unsplit(args.unsplit, args.seed)
    elif args.swarm:
        serve_swarm(args.requests, args.seed, json.loads(args.swarm))
    else:
        ap.error("name --unsplit N or --swarm CONFIGS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
