"""Why the paper's MDP does not teach constraint respect: what its reward pays a policy that
breaks every request, beside one that breaks none, and what our rewards per legal request and
per legal layer pay the same two (no training: two fixed policies, same slots)."""
from __future__ import annotations

import numpy as np

from splitinfer.bench.figures import pyplot_module
from splitinfer.bench.paper.common import Ctx, Figure, figure_csv, save_figure, make_scenario
from splitinfer.bench.paper.rl_runs import SHORT, paper_run


#: our constraint rewards, by the label the row gives them
OURS = {"request": "ours per legal request", "layer": "ours per legal layer"}


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def paper_return(net: str, policy: str, episodes: int, seed: int, reward: str = "paper") -> dict:
    """Mean episode return of ``splitinfer/Paper-v0`` and constraint respect (per step, per request)
    for ``policy``: ``"never"`` (never allocate, never move: every layer falls to the UAV holding
    the activation, so every request breaks the one-UAV-per-layer rule) or ``"legal"`` (a random
    action among those the masks allow: no request breaks any constraint), under the constraint
    term ``reward`` (:data:`planner.training.paper_env.REWARDS`)."""
    from planner.evaluation.respect import respect
    from planner.training.paper_env import PaperEnv

    env = PaperEnv(make_scenario(net=net, uavs=5, seed=seed), masked=policy == "legal", reward=reward)
    rng = np.random.default_rng([seed, 41])
    returns, total = [], None
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, ret = False, 0.0
        while not done:
            if policy == "never":
                action = np.array([0, 0])
            else:
                m = env.action_masks()
                action = np.array([rng.choice(np.flatnonzero(m[:2])), rng.choice(np.flatnonzero(m[2:]))])
            obs, r, done, _, _ = env.step(action)
            ret += r
        returns.append(ret)
        rs = respect(env.state, env.plan())
        total = rs if total is None else total + rs
    return {"return": float(np.mean(returns)), "respect_steps": total.steps_ok / max(total.steps, 1),
            "respect_requests": total.requests_ok / max(total.requests, 1)}


def fig08_reward(ctx: Ctx) -> list[Figure]:
    from planner.training.rl import tail_mean

    episodes = 5 if ctx.quick else 50
    nets = ["lenet", "alexnet"]
    res = {(net, p): paper_return(net, p, episodes, ctx.seed + 3000) for net in nets for p in ("never", "legal")}
    alt = {(net, p, rw): paper_return(net, p, episodes, ctx.seed + 3000, rw)["return"]
           for net in nets for p in ("never", "legal") for rw in OURS}
    f1 = figure_csv(ctx, "fig08_reward.csv", ["net", "policy", "reward", "mean_return", "respect_steps",
                                              "respect_requests"],
                    [[n, p, "paper", r["return"], r["respect_steps"], r["respect_requests"]] for (n, p), r in res.items()]
                    + [[n, p, rw, v, res[(n, p)]["respect_steps"], res[(n, p)]["respect_requests"]]
                       for (n, p, rw), v in alt.items()])
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    x = np.arange(len(nets))
    for k, (p, label) in enumerate((("never", "breaks every request"), ("legal", "breaks none"))):
        ax.bar(x + (k - 0.5) * 0.35, [res[(n, p)]["return"] for n in nets], 0.35, label=label)
    ax.set_xticks(x, nets)
    ax.set_ylabel("mean episode return (paper MDP)")
    ax.legend(fontsize=8)
    png = save_figure(fig, ctx, "fig08_reward.png", f"splitinfer/Paper-v0, 5 UAVs, {episodes} slots per bar, "
                                              "S_f = 1; no training: two fixed policies")
    share = {n: res[(n, "never")]["return"] / res[(n, "legal")]["return"] for n in nets}
    trained = {v: paper_run(ctx, "alexnet", v) for v in ("request", "ours")}  # the two rewards of ours, learnt
    ours = "; ".join(f"{n}: breaking every request earns {res[(n, 'never')]['return']:.1f} "
                     f"({100 * res[(n, 'never')]['respect_steps']:.1f} % of steps legal, "
                     f"{100 * res[(n, 'never')]['respect_requests']:.0f} % of requests), breaking none "
                     f"{res[(n, 'legal')]['return']:.1f} ({100 * share[n]:.0f} % as much for the first); "
                     + ", ".join(f"{OURS[rw]} {alt[(n, 'never', rw)]:.1f} against {alt[(n, 'legal', rw)]:.1f}"
                                 for rw in OURS) for n in nets)
    ours += ("; trained on AlexNet from scratch (S_f = 1, the layer-taken bit in the state): "
             + "; ".join(f"{SHORT[v]}: mean return of the last tenth of episodes {_num(tail_mean(r.run.curve))}, "
                         f"{100 * r.check['legal_layers']:.0f} % of layers legal, "
                         f"{100 * r.check['respect_requests']:.0f} % of requests ({r.trained()})"
                         for v, r in trained.items()))
    return [Figure("fig08-reward", "Why respect per request stays low: the paper's reward per legal step",
                   "the reward (eqs. 13-15) makes the agent respect the constraints (Fig. 8: 91-96 %)", ours,
                   "n/a", "paper MDP, two fixed policies + training (PPO)", [png, f1],
                   "the reward pays +1 for every step that keeps the constraints, and one illegal choice per "
                   "layer (a layer no UAV takes) costs one step of N: a policy that never allocates keeps most "
                   "steps legal and most of the reward while no request is served as the constraints demand, so "
                   "the gradient towards full respect is a small part of the return. Our rewards pay the first "
                   "policy nothing for the constraints (what is left is the latency and QoS terms) and the second "
                   "as the paper's does. Per legal request, a policy starting at random must get the formation and "
                   "all L x N steps of a request right before anything is paid; per legal layer, N steps",
                   {**{f"{n}/{p}": r for (n, p), r in res.items()},
                    **{f"{n}/{p}/{rw}": v for (n, p, rw), v in alt.items()},
                    **{f"trained/{v}": r.summary() for v, r in trained.items()}})]
