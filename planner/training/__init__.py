"""Training the learned planners' policies: the gym environments (the per-layer MDP and the
paper's, and their registration), RL by PPO/A2C, behaviour cloning, DAgger, PPO after imitation,
the any-swarm scorer and its trainer, held-out selection, the SB3-numpy weight bridge and the
reward-curve figure."""
