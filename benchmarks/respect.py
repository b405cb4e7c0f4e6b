"""Constraint respect of planners as served, over many fresh random slots (episodes).

Each episode is one random feasible slot of the scenario (hot cells, start cells, Poisson
requests; planner.evaluation.episodes.sample_slot), planned through the same interface the runtime calls,
then checked step by step and request by request (planner.evaluation.respect.respect: one UAV per cell,
reachable cells, hot cells covered, every layer on a UAV with memory and compute left).

    python -m benchmarks.respect                          # ppo-raw on lenet, alexnet, vgg16, 1000 episodes
    python -m benchmarks.respect --nets lenet --planners ppo-raw,greedy,random --episodes 2000

``ppo-raw`` is the shipped masked policy deciding alone; the polished ``ppo`` keeps its
positions and only takes moves that keep every cap, so it respects at least as much.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def measure(net: str, planner_name: str, episodes: int, seed: int) -> dict:
    import numpy as np

    from planner.planners.registry import make_planner
    from planner.policy.files import served_history
    from planner.evaluation.episodes import sample_slot
    from planner.evaluation.respect import respect
    from splitinfer.core.config import resolve_scenario

    scenario = resolve_scenario(overrides={"net": net, "uavs": 5})
    planner = make_planner(planner_name, scenario)
    total, t0 = None, time.perf_counter()
    for ep in range(episodes):
        state = sample_slot(scenario, np.random.default_rng([seed, ep]))
        r = respect(state, planner.plan(state))
        total = r if total is None else total + r
    return {"net": net, "planner": planner_name, "episodes": episodes, "requests": total.requests,
            "respect_requests": total.requests_ok / max(total.requests, 1),
            "respect_steps": total.steps_ok / max(total.steps, 1), "wall_s": time.perf_counter() - t0,
            "policy": served_history(planner)}  # a learned planner's policy file and what trained it


def main(argv: list[str] | None = None) -> int:
    from splitinfer.cli import DefaultsFormatter

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=DefaultsFormatter)
    p.add_argument("--nets", default="lenet,alexnet,vgg16", help="comma-separated nets (5-UAV default scenarios)")
    p.add_argument("--planners", default="ppo-raw", help="comma-separated planners, as --planner names them")
    p.add_argument("--episodes", type=int, default=1000, help="fresh random slots per net and planner")
    p.add_argument("--seed", type=int, default=20_000, help="first seed of the episodes' random slots")
    p.add_argument("--out", metavar="FILE.json", help="also write the rows as JSON (default: print only)")
    args = p.parse_args(argv)
    from planner.policy.files import served_line

    rows = []
    for net in args.nets.split(","):
        for name in args.planners.split(","):
            row = measure(net.strip(), name.strip(), args.episodes, args.seed)
            rows.append(row)
            print(f"{row['net']:8} {row['planner']:8} {row['episodes']} episodes, {row['requests']} requests: "
                  f"respect per request {row['respect_requests']:.2%}, per step {row['respect_steps']:.2%} "
                  f"({row['wall_s']:.0f} s)", flush=True)
            if row["policy"]:  # what the learned planner's network is: the name alone does not say
                print(f"         {served_line(row['planner'], row['policy'])}", flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # e.g. runs/, which .gitignore covers
        Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
