"""Train a MaskablePPO policy with stable-baselines3's own API on splitinfer/Layer-v0; save model.zip.

    python examples/policies/train_maskable.py [STEPS]          # writes ./model.zip
    splitinfer launch --net lenet --uavs 3 --policy model.zip   # serves it on a live swarm
"""
import sys

import gymnasium as gym
from sb3_contrib import MaskablePPO

import planner.training.registration  # noqa: F401  registers splitinfer/Layer-v0 and splitinfer/Paper-v0

steps = int(sys.argv[1]) if len(sys.argv) > 1 else 20_000
env = gym.make("splitinfer/Layer-v0", net="lenet", uavs=3)  # one episode: one slot of 3 UAVs
model = MaskablePPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
model.learn(total_timesteps=steps)
model.save("model.zip")
