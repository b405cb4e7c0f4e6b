"""Short training runs for the paper suite's learning figures, and the checks run on their agents.

Each run trains with :mod:`planner.training.rl`'s own model factory (the paper's Table 2
hyperparameters), records one point per finished episode, and can continue on another
environment (a UAV joining or leaving: the per-layer observation pads to 8 UAVs, so one policy
keeps serving). The agents are then checked over fresh random slots with
:func:`planner.evaluation.respect.respect`, the same check ``splitinfer plan`` reports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from splitinfer.core.config import Scenario


def _venv(make, n_envs: int, seed: int):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda k=k: Monitor(make()) for k in range(n_envs)])
    venv.seed(seed)
    return venv


def make_env(scenario: Scenario, env: str, masked: bool, s_f: float | None = None, qos: str = "paper",
             reward: str = "paper", observe_taken: bool = False):
    """The per-layer env, or the paper's MDP with its QoS term shaped by ``qos``
    (:mod:`splitinfer.bench.qos_rewards`: the paper's own, or a demand baseline of Fig. 14) and its
    constraint term per legal step (``reward="paper"``) or ours per legal request or layer, its state
    as the paper's or with ours saying whether the current layer is taken (``observe_taken``)."""
    from planner.training.layer_env import LayerEnv
    from planner.training.paper_env import PaperEnv

    from splitinfer.bench.qos_rewards import QosTerm

    if env == "paper":
        s = 1.0 if s_f is None else s_f
        return QosTerm(PaperEnv(scenario, masked=masked, s_f=s if qos == "paper" else 0.0, reward=reward,
                                observe_taken=observe_taken), qos, s)
    return LayerEnv(scenario, masked=masked)


class Run:
    """A model and its reward curve: ``(timestep, episode return, episode length)`` per episode."""

    def __init__(self, scenario: Scenario, algo: str = "ppo", masked: bool = True, env: str = "layer",
                 seed: int = 0, s_f: float | None = None, qos: str = "paper", reward: str = "paper",
                 observe_taken: bool = False) -> None:
        import torch

        from planner.training.rl import TrainConfig, make_model

        torch.set_num_threads(1)
        self.scenario, self.algo, self.masked, self.env, self.seed, self.s_f = scenario, algo, masked, env, seed, s_f
        self.qos, self.reward, self.observe_taken = qos, reward, observe_taken
        self.cfg = TrainConfig(scenario, algo=algo, masked=masked, env=env, seed=seed, imitation_slots=0)
        self.venv = _venv(lambda: make_env(scenario, env, masked, s_f, qos, reward, observe_taken), self.cfg.n_envs,
                          seed)
        self.model = make_model(self.cfg, self.venv)
        self.curve: list[tuple[int, float, int]] = []
        self.qos_curve: list[tuple[int, float, float]] = []  # paper MDP: (timestep, QoS return, fraction of hot cells covered)
        self.phases: list[tuple[int, str]] = [(0, f"{scenario.uavs} UAVs")]

    def learn(self, steps: int) -> "Run":
        from planner.training.rl import curve_callback

        from stable_baselines3.common.callbacks import CallbackList

        callbacks = CallbackList([curve_callback(self.curve, steps, None), _qos_callback(self.qos_curve)])
        self.model.learn(total_timesteps=steps, callback=callbacks, reset_num_timesteps=False)
        return self

    def switch(self, scenario: Scenario, label: str) -> "Run":
        """Continue on another scenario (e.g. one more UAV): same model, new environments."""
        self.scenario = scenario
        self.model.set_env(_venv(lambda: make_env(scenario, self.env, self.masked, self.s_f, self.qos, self.reward,
                                                  self.observe_taken), self.cfg.n_envs, self.seed))
        self.phases.append((int(self.model.num_timesteps), label))
        return self

    def check(self, episodes: int, seed: int = 10_000, use_masks: bool | None = None) -> dict:
        """Respect per request and per step, and hot-cell coverage, over fresh slots (deterministic)."""
        from planner.evaluation.respect import respect

        masks = self.masked if use_masks is None else use_masks
        env = make_env(self.scenario, self.env, masked=masks, s_f=self.s_f, observe_taken=self.observe_taken)
        base = env.unwrapped  # the paper's MDP comes wrapped in its QoS term
        total, covered, layers, formations = None, 0, 0.0, 0
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep)
            done = False
            while not done:
                kw = {"action_masks": env.action_masks()} if masks and self.masked and self.algo == "ppo" else {}
                action, _ = self.model.predict(obs, deterministic=True, **kw)
                if masks and not kw and self.env == "layer":  # A2C has no masked variant: served with masks
                    m = env.action_masks()
                    if not m[int(action)]:
                        action = int(np.flatnonzero(m)[0])
                obs, _, done, _, info = env.step(action)
            layers += info.get("legal_layers", 0.0)
            formations += bool(info.get("legal_formation", False))
            state = base.state if self.env == "paper" else base.session.state
            r = respect(state, base.plan())
            covered += r.hot_covered
            total = r if total is None else total + r
        return {"episodes": episodes, "respect_requests": total.requests_ok / max(total.requests, 1),
                "respect_steps": total.steps_ok / max(total.steps, 1), "hot_coverage": covered / max(episodes, 1),
                **({"legal_layers": layers / max(episodes, 1), "legal_formation": formations / max(episodes, 1)}
                   if self.env == "paper" else {})}


def _qos_callback(curve: list):
    """Per finished episode of the paper's MDP: its QoS return and the hot cells it covered."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Qos(BaseCallback):
        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                if done and "hot_fraction" in info:
                    curve.append((self.num_timesteps, float(info["qos_return"]), float(info["hot_fraction"])))
            return True

    return Qos()


def trend(curve: list[tuple[int, float, int]], frac: float = 0.2) -> tuple[float | None, float | None]:
    """Mean return over the first and the last ``frac`` of the episodes."""
    if len(curve) < 2:
        return None, None
    r = np.array([c[1] for c in curve])
    k = max(1, int(len(r) * frac))
    return float(r[:k].mean()), float(r[-k:].mean())


def smooth(curve, points: int = 40) -> tuple[np.ndarray, np.ndarray]:
    if not curve:
        return np.array([]), np.array([])
    t = np.array([c[0] for c in curve], dtype=float)
    r = np.array([c[1] for c in curve], dtype=float)
    k = max(1, len(r) // points)
    return t[k - 1:], np.convolve(r, np.ones(k) / k, mode="valid")


def with_uavs(s: Scenario, n: int) -> Scenario:
    return dataclasses.replace(s, uavs=n)
