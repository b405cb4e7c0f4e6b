"""Importing this module registers the gymnasium ids of the two environments:
``splitinfer/Layer-v0`` (:class:`planner.training.layer_env.LayerEnv`) and ``splitinfer/Paper-v0``
(:class:`planner.training.paper_env.PaperEnv`); then ``gymnasium.make("splitinfer/Layer-v0", net="alexnet")``.
"""
from __future__ import annotations

import gymnasium as gym

#: gymnasium id -> entry point (loaded on the first ``gymnasium.make``)
IDS = {"splitinfer/Layer-v0": "planner.training.layer_env:LayerEnv",
       "splitinfer/Paper-v0": "planner.training.paper_env:PaperEnv"}


def register() -> None:
    for env_id, entry in IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry)


register()
