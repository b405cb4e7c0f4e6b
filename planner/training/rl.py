"""Training runs: one folder per run with the policy, the resolved config, the reward curve and
an evaluation, so every figure traces back to its command (rl-baselines3-zoo's habit).

Defaults are the paper's Table 2, which are stable-baselines v2 PPO2's defaults: gamma 0.99,
lr 2.5e-4, 4 envs x 128 steps = batch 512, 4 epochs (4 minibatches of 128), GAE lambda 0.95,
clip 0.2, MlpPolicy 2x64 (tanh). ``masked`` trains sb3-contrib's MaskablePPO on
``splitinfer/Layer-v0``; unmasked trains SB3's PPO on the paper's MDP (``splitinfer/Paper-v0``)
or, with ``env="layer"``, on the per-layer env without masks. A2C (the paper's actor-critic
comparison) has no masked variant in SB3: it trains unmasked on the per-layer env and is served
with masks.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from splitinfer.core.config import Scenario

from planner.solvers.budgets import SEARCH_MOVES


@dataclass
class TrainConfig:
    scenario: Scenario
    algo: str = "ppo"  # ppo | a2c
    masked: bool = True
    env: str = "layer"  # layer | paper (paper only unmasked/masked PPO comparison)
    steps: int = 100_000  # a default run takes about 3 minutes on 2 cores (README)
    seed: int = 0
    n_envs: int = 4
    n_steps: int = 128
    learning_rate: float = 2.5e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    n_epochs: int = 4
    batch_size: int = 128
    ent_coef: float = 0.01
    roster: tuple[int, int] | None = None  # train over rosters of lo..hi UAVs (joins/leaves)
    imitation_slots: int = 200  # expert slots for the behaviour-cloning warm start (0 = pure RL)
    bc_epochs: int = 30
    val_slots: int = 40  # held-out slots deciding whether PPO's result or the imitation start is kept (0: keep PPO's)
    hidden: int = 64  # width of the actor's and critic's two tanh layers (the paper: 64)
    expert_cache: Path | None = None  # keep the expert's steps here, and reuse them when present
    expert_search_moves: int = SEARCH_MOVES  # the expert's local search per slot, evaluated moves
    expert: str = "search"  # "search" (greedy + search) or "milp" (also the flow MILP; planner.training.imitation)
    eval_episodes: int = 200
    curve_every: int = 10_000  # env steps between points of the held-out learning curve
    curve_slots: int = 50  # held-out slots the curve is measured on (0: no curve)
    command: str = ""  # the command line that started the run, written into the policy's meta
    curve_cache: Path | None = None  # keep the curve's reference lines here, reuse them when present
    keep_every: int = 0  # score on val_slots every this many steps and keep the best checkpoint (0: the last)
    out: Path = field(default_factory=lambda: Path("runs"))

    def to_json(self) -> dict:
        d = asdict(self)
        d["scenario"] = self.scenario.to_json()
        d["out"] = str(self.out)
        d["expert_cache"] = None if self.expert_cache is None else str(self.expert_cache)
        d["curve_cache"] = None if self.curve_cache is None else str(self.curve_cache)
        return d


def make_env(cfg: TrainConfig, masked: bool | None = None):
    from planner.training.layer_env import LayerEnv
    from planner.training.paper_env import PaperEnv

    masked = cfg.masked if masked is None else masked
    if cfg.env == "paper":
        return PaperEnv(cfg.scenario, masked=masked)
    return LayerEnv(cfg.scenario, masked=masked, roster=cfg.roster)


def make_model(cfg: TrainConfig, venv):
    """The SB3 model ``cfg`` trains (MaskablePPO, PPO or A2C, Table 2's hyperparameters) on ``venv``."""
    from planner.training.sb3_logging import log_nowhere

    h = cfg.hidden
    policy_kwargs = {"net_arch": {"pi": [h, h], "vf": [h, h]}}
    common = dict(learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                  n_steps=cfg.n_steps, policy_kwargs=policy_kwargs, seed=cfg.seed, verbose=0,
                  ent_coef=cfg.ent_coef, device="cpu")
    if cfg.algo == "a2c":
        from stable_baselines3 import A2C

        common["n_steps"] = 5
        common["learning_rate"] = 7e-4
        return log_nowhere(A2C("MlpPolicy", venv, **common))
    if cfg.masked:
        from sb3_contrib import MaskablePPO

        return log_nowhere(MaskablePPO("MlpPolicy", venv, n_epochs=cfg.n_epochs, batch_size=cfg.batch_size,
                                       clip_range=cfg.clip_range, **common))
    from stable_baselines3 import PPO

    return log_nowhere(PPO("MlpPolicy", venv, n_epochs=cfg.n_epochs, batch_size=cfg.batch_size,
                           clip_range=cfg.clip_range, **common))


def initial_policy(scenario: Scenario, seed: int = 0, hidden: int = 64):
    """The served MLP of the untrained network a masked PPO run with ``seed`` and ``hidden`` begins
    with (the start of a policy trained by PPO alone; SB3 seeds its weights from ``seed``)."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.policy import files
    from planner.training.sb3_weights import from_sb3

    torch.set_num_threads(1)
    cfg = TrainConfig(scenario, seed=seed, hidden=hidden, imitation_slots=0)
    model = make_model(cfg, DummyVecEnv([lambda: make_env(cfg)]))
    return from_sb3(model, files.signature(scenario), start_meta(cfg, 0.0, None))


def curve_callback(curve: list, total: int, progress):
    """An SB3 callback appending each finished episode's (timestep, return, length) to ``curve``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                ep = info.get("episode")
                if done and ep:
                    curve.append((self.num_timesteps, float(ep["r"]), int(ep["l"])))
            if progress:
                progress("ppo", self.num_timesteps, max(total, self.num_timesteps))
            return True

    return Curve()


def train(cfg: TrainConfig, run_dir: Path, progress=None) -> dict:
    """Imitation warm start, then PPO/A2C; ``progress(phase, done, total)`` hears each phase
    ("imitation" slots, "cloning" with total None, "ppo" steps, "baselines" slots)."""
    import torch
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.policy import files
    from planner.training.sb3_weights import from_sb3

    torch.set_num_threads(1)
    run_dir.mkdir(parents=True, exist_ok=True)
    venv = DummyVecEnv([lambda k=k: Monitor(make_env(cfg)) for k in range(cfg.n_envs)])
    venv.seed(cfg.seed)
    model = make_model(cfg, venv)
    curve: list[tuple[int, float, int]] = []
    t0 = time.perf_counter()
    bc_accuracy = None
    if cfg.imitation_slots and cfg.env == "layer":
        from planner.training.imitation import clone, collect

        cache = cfg.expert_cache
        if cache is not None and Path(cache).is_file():
            with np.load(cache) as z:
                data = tuple(z[k] for k in ("obs", "masks", "acts", "rtg"))
        else:
            data = collect(cfg.scenario, cfg.imitation_slots, cfg.seed, cfg.roster,
                           progress=(lambda k, n: progress("imitation", k, n)) if progress else None,
                           search_moves=cfg.expert_search_moves, expert=cfg.expert)
            if cache is not None:
                np.savez(cache, obs=data[0], masks=data[1], acts=data[2], rtg=data[3])
        if progress:
            progress("cloning", 0, None)
        bc_accuracy = clone(model, data, epochs=cfg.bc_epochs, seed=cfg.seed)
    bc_s = time.perf_counter() - t0
    start = None
    if cfg.env == "layer":  # the policy PPO starts from: the imitation warm start, or the untrained init
        start = from_sb3(model, files.signature(cfg.scenario), start_meta(cfg, bc_s, bc_accuracy))
        files.save(start, run_dir / "start.npz")
    check = bc_accuracy is not None and cfg.val_slots > 0
    if check:  # PPO may lose what imitation taught: keep the better of the two on held-out slots
        import copy

        from planner.training.held_out import random_slots

        slots = random_slots(cfg.scenario, cfg.val_slots, cfg.seed, cfg.roster)
        warm = copy.deepcopy(model.policy.state_dict())
        warm_score = held_out_score(model, cfg, slots)
    callbacks = [curve_callback(curve, cfg.steps, progress)]
    held_out_points: list[tuple[int, float]] = []
    if cfg.curve_slots and cfg.env == "layer" and not cfg.roster:
        from planner.training import learning_curve
        from planner.training.held_out import test_slots

        test = test_slots(cfg.scenario, cfg.curve_slots, cfg.seed)
        sig = files.signature(cfg.scenario)
        callbacks.append(learning_curve.callback(test, cfg.curve_every, lambda m: from_sb3(m, sig, {}),
                                                 held_out_points))
    best: dict = {}
    if cfg.keep_every and cfg.env == "layer" and cfg.val_slots > 0:
        from planner.training.checkpoints import best_callback
        from planner.training.held_out import random_slots

        val = random_slots(cfg.scenario, cfg.val_slots, cfg.seed, cfg.roster)
        callbacks.append(best_callback(cfg.keep_every, lambda m: held_out_score(m, cfg, val), best))
    model.learn(total_timesteps=cfg.steps, callback=callbacks)
    if best:
        model.policy.load_state_dict(best["state"])
    kept = "ppo"
    if check:
        score = held_out_score(model, cfg, slots)
        if warm_score < score:
            model.policy.load_state_dict(warm)
            kept, score = "imitation", warm_score
    wall = time.perf_counter() - t0
    model.save(run_dir / "model.zip")
    meta = {"algo": cfg.algo, "masked": cfg.masked, "env": cfg.env, "steps": cfg.steps, "seed": cfg.seed,
            "imitation_slots": cfg.imitation_slots, "expert": cfg.expert, "bc_epochs": cfg.bc_epochs, "hidden": cfg.hidden,
            "train_s": wall, "imitation_s": bc_s, "bc_accuracy": bc_accuracy,
            **({"kept": kept, "val_slots": cfg.val_slots, "val_mean_total_s": score} if check else {}),
            **({"command": cfg.command} if cfg.command else {}),
            **({"ppo_steps": best["steps"] if kept == "ppo" else 0, "keep_every": cfg.keep_every,
                "kept_val_mean_total_s": best["score"]} if best else {})}
    if cfg.env == "layer":
        policy = from_sb3(model, files.signature(cfg.scenario), meta)
        if not cfg.roster:
            meta["paired_vs_start"] = against_start(cfg, start, policy)
        files.save(policy, run_dir / "policy.npz")
    (run_dir / "config.json").write_text(json.dumps(cfg.to_json(), indent=2))
    write_curve(curve, run_dir, cfg, meta, progress)
    if held_out_points:
        s = cfg.scenario
        begin = (f"imitation ({cfg.imitation_slots} expert slots)" if bc_accuracy is not None else "from scratch")
        learning_curve.write(run_dir, held_out_points, learning_curve.references(s, test, progress, cfg.curve_cache),
                             f"{cfg.algo} on {s.net}, {s.uavs} UAVs: {cfg.steps:,} steps in {wall:.0f} s; "
                             f"{len(test)} held-out slots", begin, s.net == "lenet",
                             {"net": s.net, "uavs": s.uavs, "ppo_steps": cfg.steps, "wall_s": wall, "seed": cfg.seed,
                              "imitation_slots": cfg.imitation_slots if bc_accuracy is not None else 0,
                              "kept": best["steps"] if best and kept == "ppo" else kept, "command": cfg.command})
    return {"train_s": wall, "episodes": len(curve), "final_return": tail_mean(curve), "meta": meta,
            "model": model}


def start_meta(cfg: TrainConfig, bc_s: float, bc_accuracy: float | None) -> dict:
    """The meta of the policy PPO starts from (``start.npz``): no PPO steps."""
    return {"algo": cfg.algo, "trainer": "imitation" if bc_accuracy is not None else "init", "ppo_steps": 0,
            "seed": cfg.seed, "imitation_slots": cfg.imitation_slots if bc_accuracy is not None else 0,
            "expert": cfg.expert, "bc_epochs": cfg.bc_epochs, "hidden": cfg.hidden, "train_s": bc_s,
            "bc_accuracy": bc_accuracy, **({"command": cfg.command} if cfg.command else {})}


#: held-out test slots of the paired comparison of a trained policy with its start
PAIRED_SLOTS = 200


def against_start(cfg: TrainConfig, start, policy) -> dict:
    """:func:`planner.evaluation.paired.paired` of ``start`` (a) against ``policy`` (b) on
    :data:`PAIRED_SLOTS` held-out test slots (:func:`planner.training.held_out.test_slots`, seed 0)."""
    from planner.evaluation.paired import paired
    from planner.training.held_out import test_slots

    return paired(start, policy, test_slots(cfg.scenario, PAIRED_SLOTS))


def held_out_score(model, cfg: TrainConfig, slots) -> float:
    """Mean total queued latency of the model's own plans (as served: numpy, masked argmax) over ``slots``."""
    from planner.policy import files
    from planner.training.held_out import mean_total
    from planner.training.sb3_weights import from_sb3

    return mean_total(from_sb3(model, files.signature(cfg.scenario), {}), slots)


def tail_mean(curve, frac: float = 0.1) -> float | None:
    """Mean return of the last ``frac`` of ``curve``'s episodes (None without any)."""
    if not curve:
        return None
    k = max(1, int(len(curve) * frac))
    return float(np.mean([r for _, r, _ in curve[-k:]]))


def write_curve(curve, run_dir: Path, cfg: TrainConfig, meta: dict, progress=None) -> None:
    """``reward_curve.csv`` and its figure (:mod:`planner.training.reward_curve`)."""
    from planner.training.plateau import plateau_step
    from planner.training.reward_curve import baseline_returns, write_figure

    with open(run_dir / "reward_curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timestep", "episode_return", "episode_length"])
        w.writerows(curve)
    s = cfg.scenario
    warm = (f"PPO starts from the imitation warm start: {cfg.imitation_slots} expert slots, "
            f"{100 * meta['bc_accuracy']:.1f} % of the expert's actions copied") if meta.get("bc_accuracy") is not None else None
    title = (f"{cfg.algo} {'masked' if cfg.masked else 'unmasked'} on {s.net}, {s.uavs} UAVs, {cfg.env} env: "
             f"{cfg.steps:,} steps in {meta['train_s']:.0f} s")
    baselines = baseline_returns(s, progress=progress) if cfg.env == "layer" and not cfg.roster else None
    write_figure(curve, run_dir / "reward_curve.png", title, baselines, plateau_step(curve), warm)


def evaluate_policy_env(cfg: TrainConfig, model, episodes: int, masked: bool, seed: int = 10_000,
                        progress=None) -> dict:
    """Constraint respect per step and per request of a trained SB3 model over fresh episodes."""
    from planner.evaluation.respect import respect

    env = make_env(cfg, masked=masked)
    total = None
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, ret = False, 0.0
        while not done:
            if cfg.masked or masked:
                kw = {"action_masks": env.action_masks()} if cfg.masked and cfg.algo == "ppo" else {}
                action, _ = model.predict(obs, deterministic=True, **kw)
                if masked and cfg.env == "layer" and not kw:
                    m = env.action_masks()
                    if not m[int(action)]:
                        action = int(np.flatnonzero(m)[0])
            else:
                action, _ = model.predict(obs, deterministic=True)
            obs, r, done, _, _ = env.step(action)
            ret += r
        returns.append(ret)
        state = env.state if cfg.env == "paper" else env.session.state
        rs = respect(state, env.plan())
        total = rs if total is None else total + rs
        if progress:
            progress("evaluation", ep + 1, episodes)
    return {"episodes": episodes, "masked_inference": masked,
            "respect_requests": total.requests_ok / max(total.requests, 1),
            "respect_steps": total.steps_ok / max(total.steps, 1), "requests": total.requests,
            "mean_return": float(np.mean(returns))}
