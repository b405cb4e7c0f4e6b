"""A training run keeps the policy its PPO steps began from, and says in the kept policy's meta how
the two compare on held-out test slots; the benchmark rebuilds the start of a PPO-alone policy."""
from __future__ import annotations

import json

import numpy as np
from splitinfer.core.config import resolve_scenario


def test_a_run_saves_its_start_and_the_paired_result_against_it(tmp_path):
    """PPO from scratch (tiny): ``start.npz`` is the untrained init (the same network
    :func:`planner.training.rl.initial_policy` rebuilds), the kept policy is the best checkpoint on
    the validation slots, its ``paired_vs_start`` compares exactly it and the start on the test
    slots, and the curve's json says the run's budget."""
    from planner.evaluation.paired import paired
    from planner.policy import files
    from planner.training.held_out import mean_total, random_slots, test_slots
    from planner.training.rl import PAIRED_SLOTS, TrainConfig, initial_policy, train

    s = resolve_scenario(overrides={"net": "lenet"})
    cfg = TrainConfig(s, steps=1024, imitation_slots=0, hidden=16, curve_every=256, curve_slots=2, out=tmp_path,
                      curve_cache=tmp_path / "refs.json", keep_every=256, val_slots=3)
    run = tmp_path / "run"
    train(cfg, run)
    start, kept = files.load(run / "start.npz"), files.load(run / "policy.npz")
    assert start.meta["ppo_steps"] == 0 and start.meta["trainer"] == "init"
    init = initial_policy(s, 0, 16)
    obs = np.linspace(-1, 1, start.layers[0][0].shape[1])
    assert np.allclose(init.logits(obs), start.logits(obs))
    assert not np.allclose(kept.logits(obs), start.logits(obs))  # PPO moved the weights
    assert kept.meta["paired_vs_start"] == paired(start, kept, test_slots(s, PAIRED_SLOTS))
    # the best checkpoint on the validation slots is the one kept, and its PPO steps are counted
    assert kept.meta["kept_val_mean_total_s"] == mean_total(kept, random_slots(s, 3, 0))
    curve = json.loads((run / "learning_curve.json").read_text())
    assert curve["ppo_steps"] == 1024 and curve["seed"] == 0 and curve["points"][0][0] == 0
    assert curve["kept"] == kept.meta["ppo_steps"] and 0 < kept.meta["ppo_steps"] <= curve["points"][-1][0]
    assert json.loads((tmp_path / "refs.json").read_text())  # the reference lines, kept for the next run


def test_the_best_checkpoint_is_the_one_kept():
    """planner.training.checkpoints keeps the weights of the lowest score, not the last ones: the
    scores are made up so that the second of four checkpoints is best."""
    import copy

    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.training.checkpoints import best_callback
    from planner.training.rl import TrainConfig, make_env, make_model

    cfg = TrainConfig(resolve_scenario(overrides={"net": "lenet"}), hidden=8, n_envs=1, n_steps=64, batch_size=64)
    model = make_model(cfg, DummyVecEnv([lambda: make_env(cfg)]))
    scores, seen, best = iter([3.0, 1.0, 2.0, 5.0]), [], {}

    def score_of(m):
        seen.append((m.num_timesteps, copy.deepcopy(m.policy.state_dict())))
        return next(scores)

    model.learn(total_timesteps=256, callback=best_callback(64, score_of, best))
    assert len(seen) == 4 and best["steps"] == seen[1][0] and best["score"] == 1.0
    assert all(torch.equal(best["state"][k], v) for k, v in seen[1][1].items())
    assert not all(torch.equal(best["state"][k], v) for k, v in seen[-1][1].items())


def test_ppo_going_on_from_a_ppo_policy_counts_the_start_s_own_steps_and_time():
    """A fine-tune started from a policy that PPO already trained (100 steps, 5 s) says so in every
    checkpoint: its PPO steps are the start's plus its own, its PPO time the start's plus its own."""
    from planner.training.finetune import finetune
    from planner.training.held_out import random_slots
    from planner.training.rl import initial_policy

    s = resolve_scenario(overrides={"net": "lenet"})
    start = initial_policy(s, 0, 16)
    start.meta.update({"ppo_steps": 100, "ppo": {"s": 5.0}})
    seen = []
    kept = finetune(s, start, 256, random_slots(s, 2, 0), chunk=128, n_envs=2, n_steps=64, critic_slots=4,
                    critic_epochs=1, log=lambda _: None, save_each=lambda p, k: seen.append((k, p.meta)))
    assert [(k, m["ppo_steps"]) for k, m in seen] == [(128, 228), (256, 356)]
    assert all(m["ppo"]["s"] > 5.0 for _, m in seen)
    assert kept.meta["ppo_steps"] in (100, 228, 356)  # the start unchanged where no checkpoint beat it
