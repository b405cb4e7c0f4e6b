"""Training speed benchmark: env steps per second per net, and which vectorisation is fastest here.

For each net it measures, side by side in one process:

- raw env stepping (masked random actions, no learning) through ``DummyVecEnv`` with 1, 4 and
  16 envs and ``SubprocVecEnv`` with 2 and 4 (one process per env);
- MaskablePPO learning (``planner.training.rl``'s model, no imitation warm start) for
  ``--learn-steps`` steps with the same vectorisations as ``splitinfer train`` could use;

and then, with whichever vectorisation learned fastest, the time to plateau: MaskablePPO trains
until the moving mean of the last ``--window`` episode returns has gained less than ``--tol``
(relative) over the last ``--span`` steps (:func:`plateau`), or until ``--max-steps`` /
``--max-seconds``. The plateau is the step where that flat stretch began; it is known (and the
run stops) ``--span`` steps later.

    python -m benchmarks.training_speed                      # lenet, alexnet, vgg16; about 3 minutes a net here
    python -m benchmarks.training_speed --nets lenet --learn-steps 20000
    python -m benchmarks.training_speed --nets lenet --seconds 1 --learn-steps 2048 --max-steps 20000 --no-results

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


RAW = [("dummy", 1), ("dummy", 4), ("dummy", 16), ("subproc", 2), ("subproc", 4)]
LEARN = [("dummy", 4), ("dummy", 16), ("subproc", 2)]


def _cfg(net: str, n_envs: int, steps: int, seed: int):
    from planner.training.rl import TrainConfig
    from splitinfer.core.config import resolve_scenario

    return TrainConfig(resolve_scenario("default", overrides={"net": net, "uavs": 5, "seed": seed}), steps=steps,
                       seed=seed, n_envs=n_envs, imitation_slots=0)


def _venv(cfg, kind: str):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from planner.training.rl import make_env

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


#: Time to plateau: the moving mean over this many episodes ...
WINDOW_EPISODES = 200
#: ... has gained less than this share of itself ...
TOL = 0.005
#: ... over this many env steps.
SPAN_STEPS = 32_768


def moving_mean_at(curve: list, step: int, window: int) -> float | None:
    """Mean return of the last ``window`` episodes finished by ``step`` (None: fewer finished)."""
    import bisect

    k = bisect.bisect_right([c[0] for c in curve], step)
    if k < window:
        return None
    return sum(c[1] for c in curve[k - window:k]) / window


def plateau(curve: list, window: int = WINDOW_EPISODES, span: int = SPAN_STEPS, tol: float = TOL,
            every: int = 2048) -> int | None:
    """First step S (a multiple of ``every``) from which the moving mean of the episode returns
    (``window`` episodes) gains at most ``tol`` of its size by S + ``span``: where learning stopped
    improving by more than ``tol``. ``curve``: (timestep, return, length) per finished episode,
    in order. None: no such S with S + ``span`` inside the curve."""
    return _first_flat(curve, window, span, tol, every, every)[0]


def _first_flat(curve: list, window: int, span: int, tol: float, every: int, start: int) -> tuple[int | None, int]:
    """:func:`plateau` from step ``start`` on: (S or None, the first S not yet decidable)."""
    last = curve[-1][0] if curve else 0
    s = start
    while s + span <= last:
        a, b = moving_mean_at(curve, s, window), moving_mean_at(curve, s + span, window)
        if a is not None and b is not None and b - a <= tol * abs(a):
            return s, s
        s += every
    return None, s


def _stopper(curve: list, window: int, span: int, tol: float, deadline: float, every: int = 2048):
    """Stops ``learn`` once the curve so far has a plateau (:func:`plateau`), or at the deadline;
    each step S is tested once, when the curve has passed S + span."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        found: int | None = None
        timed_out = False
        next_s = every

        def _on_rollout_end(self) -> None:
            self.found, self.next_s = _first_flat(curve, window, span, tol, every, self.next_s)
            self.timed_out = time.perf_counter() > deadline

        def _on_step(self) -> bool:
            return self.found is None and not self.timed_out

    return Stop()


def learn(net: str, kind: str, n: int, steps: int, seed: int, until_plateau: dict | None = None) -> dict:
    """MaskablePPO for ``steps`` steps; with ``until_plateau`` (window, span, tol, max_s) it stops
    at the plateau instead (``steps`` is then the most it runs) and says when the plateau began."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from planner.training.rl import curve_callback, make_model, tail_mean

    torch.set_num_threads(1)
    cfg = _cfg(net, n, steps, seed)
    venv = _venv(cfg, kind)
    curve: list = []
    stop = None
    try:
        venv.seed(seed)
        model = make_model(cfg, venv)
        t0 = time.perf_counter()
        stamps: list = []  # (timestep, wall seconds) at each rollout's end: the wall time to a step
        cb = [curve_callback(curve, steps, lambda _p, k, _n: stamps.append((k, time.perf_counter() - t0)))]
        if until_plateau:
            u = until_plateau
            stop = _stopper(curve, u["window"], u["span"], u["tol"], t0 + u["max_s"])
            cb.append(stop)
        model.learn(total_timesteps=steps, callback=CallbackList(cb))
        wall = time.perf_counter() - t0
        done = model.num_timesteps
    finally:
        venv.close()
    out = {"steps_per_s": done / wall, "wall_s": wall, "steps": done, "episodes": len(curve),
           "final_return": tail_mean(curve)}
    if until_plateau:
        at = stop.found
        out.update({"plateau_step": at, "plateau_s": _wall_at(stamps, at), "stopped": (
            "plateau" if at is not None else "time" if stop.timed_out else "steps"),
            "return_at_plateau": None if at is None else moving_mean_at(curve, at, until_plateau["window"]),
            "first_return": moving_mean_at(curve, curve[until_plateau["window"] - 1][0], until_plateau["window"])
            if len(curve) >= until_plateau["window"] else None, **until_plateau})
    return out


def _wall_at(stamps: list, step: int | None) -> float | None:
    """Wall seconds into the run when ``step`` was reached (the first stamp at or past it)."""
    if step is None:
        return None
    return next((s for k, s in stamps if k >= step), stamps[-1][1] if stamps else None)


def markdown(rows: list[dict], load: str, learn_steps: int) -> str:
    from benchmarks._results import table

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
        body.append(cells)
    header = ["net", *[f"env only: {k}" for k in rows[0]["raw"]], *[f"PPO learn: {k}" for k in rows[0]["learn"]]]
    text = ("Env steps per second, 5 UAVs, default preset, per-layer masked env (`planner.training.layer_env.LayerEnv`). "
            "\"env only\": masked random actions, no learning; \"PPO learn\": MaskablePPO as `splitinfer train` "
            f"builds it ({learn_steps:,} steps, no imitation warm start), ratio against DummyVecEnv x4 (train's "
            f"default). Other jobs may have shared the machine ({load}): compare within a row.\n\n")
    text += table(header, body)
    runs = [r for r in rows if r.get("plateau")]
    if runs:
        u = runs[0]["plateau"]
        text += ("\nTime to plateau, with each net's fastest learner above: MaskablePPO from scratch (no imitation "
                 f"warm start) until the moving mean of the last {u['window']} episode returns gains less than "
                 f"{100 * u['tol']:g} % of itself over {u['span']:,} steps (`benchmarks/training_speed.py:plateau`), "
                 f"at most {u['max_steps']:,} steps or {u['max_s']:.0f} s. The plateau step is where that flat "
                 f"stretch began (the run stops {u['span']:,} steps later, when it is known); the wall time is the "
                 "run's own to that step. More envs also mean a larger rollout per update (n envs x 128 steps), so the "
                 "vectorisation changes how many steps learning takes, not only how fast they run.\n\n")
        prow = []
        for r in runs:
            p = r["plateau"]
            ret = lambda v: "-" if v is None else f"{v:.4g}"  # noqa: E731
            prow.append([r["net"], p["vec"], f"{p['steps']:,} in {p['wall_s']:.0f} s ({p['steps_per_s']:,.0f}/s)",
                         "-" if p["plateau_step"] is None else f"**{p['plateau_step']:,}**",
                         "-" if p["plateau_s"] is None else f"**{p['plateau_s']:.0f} s**",
                         f"{ret(p['first_return'])} -> {ret(p['return_at_plateau'])}", p["episodes"],
                         {"plateau": "plateau", "time": f"time limit ({p['max_s']:.0f} s)",
                          "steps": f"step limit ({p['max_steps']:,})"}[p["stopped"]]])
        text += table(["net", "vectorisation", "ran (steps, wall)", "plateau step", "time to plateau",
                       f"moving mean return: first {runs[0]['plateau']['window']} episodes -> at the plateau",
                       "episodes", "stopped by"], prow)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nets", default="lenet,alexnet,vgg16")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of raw stepping per vectorisation")
    ap.add_argument("--learn-steps", type=int, default=8192)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=int, default=WINDOW_EPISODES, help="plateau: episodes in the moving mean")
    ap.add_argument("--tol", type=float, default=TOL, help="plateau: least relative gain that counts as improving")
    ap.add_argument("--span", type=int, default=SPAN_STEPS, help="plateau: steps the gain is measured over")
    ap.add_argument("--max-steps", type=int, default=300_000, help="plateau run: most steps")
    ap.add_argument("--max-seconds", type=float, default=150.0, help="plateau run: most wall seconds")
    ap.add_argument("--no-plateau", action="store_true", help="only the steps per second")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--from", dest="from_", type=Path, help="render the rows of an earlier --out file instead of running")
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from benchmarks._results import load_average, update_section

    saved = json.loads(args.from_.read_text()) if args.from_ else {"rows": []}
    rows = saved["rows"]
    for net in [] if args.from_ else args.nets.split(","):
        raw = {f"{k} x{n}": raw_steps_per_s(net, k, n, args.seconds, args.seed) for k, n in RAW}
        print(json.dumps({"net": net, "raw": raw}), file=sys.stderr, flush=True)
        lr = {f"{k} x{n}": learn(net, k, n, args.learn_steps, args.seed) for k, n in LEARN}
        print(json.dumps({"net": net, "learn": lr}), file=sys.stderr, flush=True)
        row = {"net": net, "raw": raw, "learn": lr}
        if not args.no_plateau:
            (kind, n), name = max(((kn, f"{kn[0]} x{kn[1]}") for kn in LEARN), key=lambda x: lr[x[1]]["steps_per_s"])
            u = {"window": args.window, "span": args.span, "tol": args.tol, "max_s": args.max_seconds,
                 "max_steps": args.max_steps}
            row["plateau"] = {"vec": name, **learn(net, kind, n, args.max_steps, args.seed, until_plateau=u)}
            print(json.dumps({"net": net, "plateau": row["plateau"]}), file=sys.stderr, flush=True)
        rows.append(row)
    load = saved.get("load") or load_average()  # the load when the rows were measured
    steps = saved.get("learn_steps", args.learn_steps)
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, "load": load, "learn_steps": steps}, indent=1))
    if not args.no_results:
        update_section("training_speed", markdown(rows, load, steps))
    for r in rows:
        print(r["net"], {k: round(v) for k, v in r["raw"].items()},
              {k: round(v["steps_per_s"]) for k, v in r["learn"].items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
