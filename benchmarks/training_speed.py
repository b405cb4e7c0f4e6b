"""Training speed benchmark: env steps per second per net, and which vectorisation is fastest here.

For each net it measures, side by side in one process:

- raw env stepping (masked random actions, no learning) through ``DummyVecEnv`` with 1, 4 and
  16 envs and ``SubprocVecEnv`` with 2 and 4 (one process per env);
- MaskablePPO learning (``planner.training``'s model, no imitation warm start) for
  ``--learn-steps`` steps with the same vectorisations as ``splitinfer train`` could use;

and the steps at which the training curve of a short run stops improving
(``planner.training.plateau_step``), with the wall time that took.

    python benchmarks/training_speed.py                      # lenet, alexnet, vgg16; about 5 minutes here
    python benchmarks/training_speed.py --nets lenet --learn-steps 20000

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

RAW = [("dummy", 1), ("dummy", 4), ("dummy", 16), ("subproc", 2), ("subproc", 4)]
LEARN = [("dummy", 4), ("dummy", 16), ("subproc", 2)]


def _cfg(net: str, n_envs: int, steps: int, seed: int):
    from planner.training import TrainConfig
    from splitinfer.config import resolve_scenario

    return TrainConfig(resolve_scenario("default", overrides={"net": net, "uavs": 5, "seed": seed}), steps=steps,
                       seed=seed, n_envs=n_envs, imitation_slots=0)


def _venv(cfg, kind: str):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from planner.training import make_env

    fns = [lambda k=k: Monitor(make_env(cfg)) for k in range(cfg.n_envs)]
    if kind == "subproc":
        return SubprocVecEnv(fns, start_method="fork")
    return DummyVecEnv(fns)


def raw_steps_per_s(net: str, kind: str, n: int, seconds: float, seed: int) -> float:
    import numpy as np

    cfg = _cfg(net, n, 0, seed)
    venv = _venv(cfg, kind)
    try:
        venv.seed(seed)
        venv.reset()
        rng = np.random.default_rng(seed)
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            masks = np.stack(venv.env_method("action_masks"))
            actions = [int(rng.choice(np.flatnonzero(m))) for m in masks]
            venv.step(np.array(actions))
            steps += n
        return steps / (time.perf_counter() - t0)
    finally:
        venv.close()


def learn(net: str, kind: str, n: int, steps: int, seed: int) -> dict:
    import torch

    from planner.training import _callback, _model, _tail_mean, plateau_step

    torch.set_num_threads(1)
    cfg = _cfg(net, n, steps, seed)
    venv = _venv(cfg, kind)
    try:
        venv.seed(seed)
        model = _model(cfg, venv)
        curve: list = []
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, callback=_callback(curve, steps, None))
        wall = time.perf_counter() - t0
    finally:
        venv.close()
    plateau = plateau_step(curve)
    return {"steps_per_s": steps / wall, "wall_s": wall, "episodes": len(curve), "final_return": _tail_mean(curve),
            "plateau_step": plateau, "plateau_s": None if plateau is None else wall * plateau / steps}


def markdown(rows: list[dict], load: str, learn_steps: int) -> str:
    from _results import table

    body = []
    for r in rows:
        raw = r["raw"]
        best_raw = max(raw, key=raw.get)
        lr = r["learn"]
        best_learn = max(lr, key=lambda k: lr[k]["steps_per_s"])
        base = lr.get("dummy x4", {}).get("steps_per_s")
        cells = [r["net"]]
        cells += [f"{raw[k]:,.0f}" + (" **best**" if k == best_raw else "") for k in raw]
        cells += [f"{lr[k]['steps_per_s']:,.0f}" + (f" ({lr[k]['steps_per_s'] / base:.2f}x)" if base else "")
                  + (" **best**" if k == best_learn else "") for k in lr]
        p = lr[best_learn]
        cells.append("-" if p["plateau_step"] is None else f"{p['plateau_step']:,} steps, {p['plateau_s']:.0f} s")
        body.append(cells)
    header = ["net", *[f"env only: {k}" for k in rows[0]["raw"]], *[f"PPO learn: {k}" for k in rows[0]["learn"]],
              "plateau (best learner)"]
    text = ("Env steps per second, 5 UAVs, default preset, per-layer masked env (`planner.env.LayerEnv`). "
            "\"env only\": masked random actions, no learning; \"PPO learn\": MaskablePPO as `splitinfer train` "
            f"builds it ({learn_steps:,} steps, no imitation warm start), ratio against DummyVecEnv x4 (train's "
            "default). Plateau: first step whose trailing 200-episode mean return is within 2 % of the final one "
            "(`planner.training.plateau_step`) in that short run. "
            f"Shared 2-core machine ({load}): compare within a row.\n\n")
    return text + table(header, body)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nets", default="lenet,alexnet,vgg16")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of raw stepping per vectorisation")
    ap.add_argument("--learn-steps", type=int, default=8192)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from _results import load_average, update_section

    rows = []
    for net in args.nets.split(","):
        raw = {f"{k} x{n}": raw_steps_per_s(net, k, n, args.seconds, args.seed) for k, n in RAW}
        print(json.dumps({"net": net, "raw": raw}), file=sys.stderr, flush=True)
        lr = {f"{k} x{n}": learn(net, k, n, args.learn_steps, args.seed) for k, n in LEARN}
        print(json.dumps({"net": net, "learn": lr}), file=sys.stderr, flush=True)
        rows.append({"net": net, "raw": raw, "learn": lr})
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    if not args.no_results:
        update_section("training_speed", markdown(rows, load_average(), args.learn_steps))
    for r in rows:
        print(r["net"], {k: round(v) for k, v in r["raw"].items()},
              {k: round(v["steps_per_s"]) for k, v in r["learn"].items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
