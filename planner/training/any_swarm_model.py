"""The SB3 side of the any-swarm policy (:mod:`planner.policy.any_swarm`): its environment and its network.

The network is a custom SB3 policy (:func:`scorer_policy_class`): the actor is one MLP applied
to every candidate row ``[global, row]`` giving that row's logit (SB3's ``action_net`` is the
identity), the critic mean-pools a per-row embedding over the present rows; neither depends
on the number of rows. Episodes (:class:`AnySwarmEnv`) draw a new swarm each time
(:func:`planner.policy.any_swarm.sample_scenario`: 3-50 UAVs, grids 4x4-12x12, device mixes, 1-6 hot
cells), so one policy learns every size.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splitinfer.core.config import Scenario

from planner.evaluation.episodes import sample_slot
from planner.policy import any_swarm

#: the scorer's width (two tanh layers)
HIDDEN = 64


class AnySwarmEnv(gym.Env):
    """One slot of a freshly drawn swarm per episode; actions are candidate rows (:mod:`planner.policy.any_swarm`)."""

    metadata = {"render_modes": []}

    def __init__(self, base: Scenario, view: any_swarm.View = any_swarm.PLAIN,
                 min_uavs: int = any_swarm.COVER["uavs"][0]) -> None:
        self.base, self.view, self.min_uavs = base, view, min_uavs
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(view.obs_size(),), dtype=np.float32)
        self.action_space = spaces.Discrete(any_swarm.MAX_CAND)
        self.session = None

    def _obs(self):
        return np.clip(self.view.observe(self.session), -10.0, 10.0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        state = sample_slot(any_swarm.sample_scenario(self.base, self.np_random, self.min_uavs), self.np_random)
        self.session = any_swarm.new_session(state)
        return self._obs(), {}

    def step(self, action):
        reward = self.session.step(int(action))
        return self._obs(), float(reward), bool(self.session.done), False, {}

    def action_masks(self) -> np.ndarray:
        return any_swarm.mask(self.session)


def scorer_policy_class(view: any_swarm.View = any_swarm.PLAIN, hidden: int = HIDDEN):
    """The SB3 policy class of the any-swarm scorer for ``view``, ``hidden`` wide (see the module docstring)."""
    import torch
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from torch import nn

    width = view.n_global + view.n_cand

    class Scorer(nn.Module):
        latent_dim_pi = any_swarm.MAX_CAND
        latent_dim_vf = hidden

        def __init__(self) -> None:
            super().__init__()
            self.pi = nn.Sequential(nn.Linear(width, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                    nn.Linear(hidden, 1))
            self.vf_embed = nn.Sequential(nn.Linear(width, hidden), nn.Tanh())
            self.vf_head = nn.Sequential(nn.Linear(hidden, hidden), nn.Tanh())

        @staticmethod
        def rows(obs):
            g = obs[:, :view.n_global]
            rows = obs[:, view.n_global:].reshape(-1, any_swarm.MAX_CAND, view.n_cand)
            return torch.cat([g.unsqueeze(1).expand(-1, any_swarm.MAX_CAND, -1), rows], dim=-1), rows[..., :1]

        def trimmed(self, obs):
            """Rows up to the last one present anywhere in the batch (present rows are a prefix)."""
            x, present = self.rows(obs)
            n = max(int(present[..., 0].sum(-1).max()), 1)
            return x[:, :n], present[:, :n]

        def forward_actor(self, obs):
            x, _ = self.trimmed(obs)
            z = self.pi(x).squeeze(-1)
            return torch.nn.functional.pad(z, (0, any_swarm.MAX_CAND - z.shape[1]))  # absent rows: masked anyway

        def forward_critic(self, obs):
            x, present = self.trimmed(obs)
            e = self.vf_embed(x) * present
            return self.vf_head(e.sum(1) / present.sum(1).clamp(min=1.0))

        def forward(self, obs):
            return self.forward_actor(obs), self.forward_critic(obs)

    class AnySwarmActorCritic(MaskableActorCriticPolicy):
        def _build_mlp_extractor(self) -> None:
            self.mlp_extractor = Scorer()

        def _build(self, lr_schedule) -> None:
            super()._build(lr_schedule)
            self.action_net = nn.Identity()  # the scorer already gives one logit per row
            self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    return AnySwarmActorCritic
