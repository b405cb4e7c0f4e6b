"""The QoS reward term of the paper's MDP, and the two demand baselines its Fig. 14 compares with.

The paper (eq. 15, after liu2020path) rewards a UAV that lands on a hot cell with
``R_Omega = S_f / (1 + uncovered hot cells)``; :class:`planner.training.paper_env.PaperEnv` computes it
and reports it per step as ``info["qos"]``. Fig. 14 compares coverage against two baselines
whose demand models come from ground-user papers ([chang2021multi]: sigmoid demand;
[liu2020path]: linear demand). They are not specified for hot cells; this is our reading, the
same MDP with only the QoS term replaced, where ``k`` hot cells of ``H`` are covered:

- ``linear``: the served demand grows linearly, ``S_f * k / H`` in all;
- ``sigmoid``: it grows as a logistic curve, ``S_f * sigmoid(10 (k / H - 1/2))`` in all (little
  until about half the hot cells are covered, then fast), rescaled to 0 at k = 0 and S_f at H.

Each step earns the increase of that total. :class:`QosTerm` wraps a ``PaperEnv`` built with
``S_f = 0`` for the baselines (so the paper's own term is absent) and adds theirs; for the paper's
shape it adds nothing. Either way it reports the episode's QoS return so far and, at the end,
the fraction of hot cells the formation covered.
"""
from __future__ import annotations

import math

import gymnasium as gym

#: the QoS reward shapes: the paper's own term, and the two baselines of Fig. 14
SHAPES = ("paper", "linear", "sigmoid")


def demand_served(shape: str, covered: int, hot: int) -> float:
    """The baseline's total QoS reward (per unit S_f) with ``covered`` of ``hot`` hot cells covered."""
    if hot <= 0:
        return 0.0
    x = covered / hot
    if shape == "linear":
        return x
    if shape == "sigmoid":
        s = lambda v: 1.0 / (1.0 + math.exp(-10.0 * (v - 0.5)))  # noqa: E731
        return (s(x) - s(0.0)) / (s(1.0) - s(0.0))
    raise ValueError(f"no demand baseline {shape!r}")


class QosTerm(gym.Wrapper):
    """``PaperEnv`` with its QoS term as ``shape`` says; ``info`` carries ``qos_return`` and, at
    the episode's end, ``hot_fraction`` (the fraction of hot cells the formation covered)."""

    def __init__(self, env, shape: str = "paper", s_f: float = 1.0) -> None:
        super().__init__(env)
        if shape not in SHAPES:
            raise ValueError(f"QoS shape must be one of {SHAPES}, got {shape!r}")
        if shape != "paper" and env.unwrapped.s_f != 0:
            raise ValueError("a demand baseline replaces the paper's term: build its PaperEnv with s_f = 0")
        self.shape, self.s_f = shape, s_f
        self.qos_return = 0.0

    def _covered(self) -> int:
        env = self.env.unwrapped
        return len(set(env.state.hot_cells) & set(env.session.placed.values()))

    def action_masks(self):
        return self.env.unwrapped.action_masks()

    def reset(self, **kw):
        self.qos_return = 0.0
        return self.env.reset(**kw)

    def step(self, action):
        before = self._covered() if self.shape != "paper" else 0
        obs, reward, done, trunc, info = self.env.step(action)
        if self.shape == "paper":
            term = float(info.get("qos", 0.0))
        else:
            hot = len(self.env.unwrapped.state.hot_cells)
            term = self.s_f * (demand_served(self.shape, self._covered(), hot)
                               - demand_served(self.shape, before, hot))
            reward += term
        self.qos_return += term
        info = {**info, "qos_return": self.qos_return}
        if done or trunc:
            hot = self.env.unwrapped.state.hot_cells
            info["hot_fraction"] = self._covered() / len(hot) if hot else 1.0
        return obs, reward, done, trunc, info
