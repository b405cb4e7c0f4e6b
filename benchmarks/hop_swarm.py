"""The runtime rung of the hop ladder (:mod:`benchmarks.hop_overhead`): one 5-UAV
``--backend native`` swarm's hops, per size, each swarm in a process of its own.

A swarm runs in a child (:func:`in_fresh_process`): this file, run by its path under
``python -P`` with ``PYTHONPATH`` naming the source tree to measure (this checkout, or a git
revision :func:`unpacked` for ``--before``), so that the child imports that tree's runtime and
no other: ``-P`` keeps this file's folder off its path, and this module imports no sibling.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

#: the checkout this file belongs to
ROOT = Path(__file__).resolve().parents[1]


def hop_times(hops: list[dict]) -> list[tuple[int, float, float, float]]:
    """(bytes, hop, wire, idle) for every transfer of one request's record: hop = the receiver's
    layer start (``begun``, after deserialising) minus the sender's layer end (``end``; the radio
    start for the captured image); wire = the receiver's last byte minus the sender's radio
    start; idle = how long the receiver had done nothing for this request before the sender's
    radio start (since its last layer or send, else since the request began: one request per
    slot, so nothing else ran on it meanwhile); None for the image's hop, which starts the
    request (what its receiver did before, setting up the slot, is not recorded)."""
    out = []
    begin = hops[0]["start"] if hops else 0.0
    for i, h in enumerate(hops):
        if h["k"] != "tx" or "arrived" not in h or i + 1 >= len(hops) or hops[i + 1]["k"] != "cpu":
            continue
        ready = hops[i - 1]["end"] if i and hops[i - 1]["k"] == "cpu" else h["start"]
        busy = [p["end"] if p["k"] == "cpu" else p["left"] for p in hops[:i]
                if (p["k"] == "cpu" and p["uav"] == h["to"]) or (p["k"] == "tx" and p["from"] == h["to"])]
        idle = h["start"] - max([begin, *busy]) if i else None
        out.append((h["bytes_sent"], hops[i + 1]["begun"] - ready, h["arrived"] - h["start"], idle))
    return out


def warm_up_slots(requests: int) -> int:
    """Slots (one request each) whose hops are not counted: a third, at least one. Cold hops
    cost several ms: the first frame of a pair (the receiver maps the sender's shared-memory pool),
    and every first touch of a page of the receiver's mapping of it (about 0.45 ms per MB here)."""
    return max(1, requests // 3) if requests > 1 else 0


def runtime_hops(net: str, requests: int, seed: int) -> dict:
    """Per hop size, on a native swarm of 5 UAVs, random routes, one request per slot, the
    warm-up slots (:func:`warm_up_slots`) not counted."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": 5, "requests": requests,
                                                      "slots": requests, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm=f"bench-hop-{net}", backend="native"))
    hop: dict[int, list[float]] = {}
    wire: dict[int, list[float]] = {}
    idle: dict[int, list[float]] = {}
    for r in result.records:
        if r.slot < warm_up_slots(requests):
            continue
        for size, full, w, gap in hop_times(r.hops):
            hop.setdefault(size, []).append(full)
            wire.setdefault(size, []).append(w)
            if gap is not None:
                idle.setdefault(size, []).append(gap)
    return {"net": net, "hops": {b: v for b, v in sorted(hop.items())}, "wires": wire, "idles": idle,
            "completed": result.summary["completed"], "matches_reference": result.summary["matches_reference"],
            "run_s": result.summary["run_s"]}


def pooled(runs: list[dict]) -> dict:
    """One net's swarms (the rounds) as one: every counted hop pooled, then medians per size."""
    def merge(key: str) -> dict[int, list[float]]:
        out: dict[int, list[float]] = {}
        for r in runs:
            for b, v in r[key].items():
                out.setdefault(int(b), []).extend(v)  # JSON made the byte counts strings
        return dict(sorted(out.items()))

    hop, wire, idle = merge("hops"), merge("wires"), merge("idles")
    return {"net": runs[0]["net"], "hop": {b: statistics.median(v) for b, v in hop.items()},
            "wire": {b: statistics.median(v) for b, v in wire.items()},
            "idle": {b: statistics.median(v) for b, v in idle.items()},
            "counts": {b: len(v) for b, v in hop.items()}, "swarms": len(runs),
            "completed": sum(r["completed"] for r in runs), "matches_reference": sum(r["matches_reference"] for r in runs),
            "run_s": sum(r["run_s"] for r in runs)}


def in_fresh_process(net: str, requests: int, seed: int, tree: Path | None = None) -> dict:
    """:func:`runtime_hops` in a process of its own (a second swarm in one coordinator process
    timed out most AlexNet requests here), importing ``tree``'s runtime (default: this checkout's)."""
    env = {**os.environ, "PYTHONPATH": str(tree or ROOT)}
    out = subprocess.run([sys.executable, "-P", str(Path(__file__).resolve()), f"{net}:{requests}", str(seed)],
                         capture_output=True, text=True, cwd=tree or ROOT, env=env)
    if out.returncode:
        raise SystemExit(f"hop_overhead: the {net} swarm (seed {seed}) failed: {out.stderr.strip()[-500:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def unpacked(ref: str, into: Path) -> Path:
    """The source tree of git revision ``ref``, unpacked under ``into`` (git archive: no worktree)."""
    tree = into / "tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", ref],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


if __name__ == "__main__":  # the child: one swarm's hops as JSON on stdout
    _net, _requests = sys.argv[1].split(":")
    print(json.dumps(runtime_hops(_net, int(_requests), int(sys.argv[2]))))
