"""PPO after imitation: MaskablePPO steps on a cloned (DAgger) policy, kept only where they help.

Imitation copies the expert's choices; it never sees what a choice costs later in the slot (the
VGG16 policy's worst slots are ones where several requests' last layers queue on one UAV, which
a copied choice does not weigh). PPO sees the queued latency itself. The served policy file holds
only the actor, so:

1. the actor's weights are loaded into a MaskablePPO actor of the same shape
   (:func:`planner.training.sb3_weights.load_actor`), on :class:`planner.training.layer_env.LayerEnv`
   with the policy's own observation;
2. the critic, which the file does not hold, is fitted to the actor's own returns-to-go on
   ``critic_slots`` rollouts before any actor update (a random critic's advantages would undo
   the imitation in the first updates);
3. PPO runs in chunks of ``chunk`` steps with a small learning rate and clip range; after each,
   the served policy (numpy, masked argmax) is scored on held-out slots; the best chunk is kept,
   and the imitation policy itself where no chunk beats it.

The kept policy's meta says what trained it: ``trainer`` ``"<imitation trainer>+ppo"`` and
``ppo_steps`` (the start's own PPO steps, if any, plus those kept: none where PPO did not help,
and the file is then the start policy unchanged).
"""
from __future__ import annotations

import copy
import time

import numpy as np

from planner.policy.networks import NumpyPolicy
from planner.training.sb3_weights import from_sb3, load_actor


def own_returns(policy, slots, gamma: float):
    """(obs, return-to-go) at every step of ``policy``'s own plans of ``slots``."""
    from planner.policy.serving import run_policy
    from planner.training.imitation import replay, returns_to_go

    obs, rtg = [], []
    for state in slots:
        steps = replay(state, run_policy(policy, state).plan(), policy.view)
        obs += [s[0] for s in steps]
        rtg += returns_to_go([s[3] for s in steps], gamma)
    return np.array(obs, np.float32), np.array(rtg, np.float32)


def fit_critic(model, obs, rtg, epochs: int, seed: int, batch: int = 256, lr: float = 1e-3) -> float:
    """Fit ``model``'s value net alone to ``rtg``; returns the final mean squared error."""
    import torch

    pol = model.policy
    params = list(pol.mlp_extractor.value_net.parameters()) + list(pol.value_net.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    x, y = torch.as_tensor(obs), torch.as_tensor(rtg)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(len(y), generator=gen)
        for s in range(0, len(y), batch):
            idx = perm[s:s + batch]
            loss = torch.nn.functional.mse_loss(pol.value_net(pol.mlp_extractor.forward_critic(x[idx])).squeeze(-1),
                                                y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        pred = pol.value_net(pol.mlp_extractor.forward_critic(x)).squeeze(-1)
        return float(torch.mean((pred - y) ** 2))


def finetune(scenario, start: NumpyPolicy, steps: int, val_slots, *, slots: str = "random",
             chunk: int = 16_384, learning_rate: float = 2e-5, clip_range: float = 0.1, gamma: float = 0.99,
             n_envs: int = 8, n_steps: int = 256, critic_slots: int = 200, critic_epochs: int = 30,
             ent_coef: float = 0.0, seed: int = 0, log=print, save_each=None, curve_slots=None,
             curve: list | None = None, temperature: float = 1.0) -> NumpyPolicy:
    """``steps`` MaskablePPO steps from ``start`` (see the module docstring); returns the kept policy.

    ``slots``: the episodes' slots (``"random"`` or ``"workload"``, :class:`planner.training.layer_env.LayerEnv`);
    ``val_slots``: the held-out slots the chunks are scored on (never the tables' seeds);
    ``save_each(policy, k)`` hears every chunk's policy; with ``curve_slots``, ``(steps, mean queued
    latency per request)`` of the start and of every chunk's policy on them is appended to ``curve``
    (:mod:`planner.training.learning_curve`; never used to choose). ``temperature``: the actor's
    head is divided by it before PPO starts, so the sampled policy explores where the cloned one
    is nearly deterministic, while the served (argmax) policy starts unchanged."""
    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.evaluation.episodes import sample_slot, workload_slot
    from planner.training.held_out import mean_total
    from planner.training.layer_env import LayerEnv
    from planner.training.learning_curve import mean_latency
    from planner.training.sb3_logging import log_nowhere

    torch.set_num_threads(1)
    view = start.meta.get("view", "plain")
    hidden = [w.shape[0] for w, _ in start.layers]
    venv = DummyVecEnv([lambda: LayerEnv(scenario, view=view, slots=slots) for _ in range(n_envs)])
    venv.seed(seed)
    model = MaskablePPO("MlpPolicy", venv, learning_rate=learning_rate, n_steps=n_steps, batch_size=256,
                        n_epochs=4, gamma=gamma, gae_lambda=0.95, clip_range=clip_range, ent_coef=ent_coef,
                        policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}}, seed=seed, verbose=0, device="cpu")
    log_nowhere(model)
    load_actor(model, start)
    if temperature != 1.0:
        with torch.no_grad():
            model.policy.action_net.weight.div_(temperature)
            model.policy.action_net.bias.div_(temperature)
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 53])
    draw = (lambda: workload_slot(scenario, rng)) if slots == "workload" else (lambda: sample_slot(scenario, rng))
    obs, rtg = own_returns(start, [draw() for _ in range(critic_slots)], gamma)
    mse = fit_critic(model, obs, rtg, critic_epochs, seed)
    best = (mean_total(start, val_slots), start, 0)
    if curve_slots:
        curve.append((0, mean_latency(start, curve_slots)))
    log(f"critic fitted to {len(rtg)} steps of the start policy's own returns (mse {mse:.3g}), "
        f"{time.perf_counter() - t0:.0f} s; start policy held-out mean total {best[0]:.6g} s")
    base = dict(start.meta)
    # a start already trained by PPO (a run going on from a ppo policy): its steps and time count too
    prior, prior_s = int(base.get("ppo_steps") or 0), float((base.get("ppo") or {}).get("s") or 0)
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        model.learn(total_timesteps=n, reset_num_timesteps=False)
        done += n
        meta = {**base, "trainer": f"{base.get('trainer', 'imitation')}+ppo", "ppo_steps": prior + done,
                "ppo": {"lr": learning_rate, "clip": clip_range, "gamma": gamma, "n_envs": n_envs, "n_steps": n_steps,
                        "temperature": temperature, "slots": slots, "s": prior_s + time.perf_counter() - t0}}
        policy = from_sb3(model, start.signature, copy.deepcopy(meta))
        score = mean_total(policy, val_slots)
        if curve_slots:
            curve.append((done, mean_latency(policy, curve_slots)))
        if save_each:
            save_each(policy, done)
        log(f"ppo {done} steps: held-out mean total {score:.6g} s (best {best[0]:.6g} at {best[2]} steps), "
            f"{time.perf_counter() - t0:.0f} s")
        if score < best[0]:
            best = (score, policy, done)
    score, kept, k = best
    if k == 0:
        kept = NumpyPolicy(start.layers, start.head, start.signature,
                           {**base, "ppo_steps": prior, "ppo_tried": {"steps": steps, "kept": "imitation",
                                                                 "val_mean_total_s": score}})
    else:
        kept.meta.update({"ppo_tried": {"steps": steps, "kept": k, "val_mean_total_s": score}})
    return kept
