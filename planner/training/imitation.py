"""Warm start for the learned planners: behaviour cloning of a fast queue-aware expert.

The expert plans a sampled slot the way ``search`` does, cheaper: a formation hill climb scored
by greedy placement, then the queue-aware local search of :mod:`planner.solvers.local_search` from
the greedy routes (``expert="search"``) or from both the greedy routes and the flow MILP's
(``expert="milp"``, as ``static+search``/``search`` place, with a small MILP node limit; slower,
better on VGG16); its plan is replayed through a :class:`~planner.policy.session.SlotSession` to
record (observation, mask, action, return-to-go) at every step. The policy's actor is fitted to the
expert's actions (masked cross-entropy) and its critic to the returns, then PPO takes over
from there (:func:`planner.training.rl.train`), so the shipped policy is still an RL policy whose
every decision comes from the network.
"""
from __future__ import annotations

import numpy as np

from splitinfer.core.plan import SlotPlan, SwarmState, in_fifo_order

from planner.evaluation.episodes import sample_slot
from planner.policy.views import PlainView
from planner.solvers.budgets import SEARCH_MOVES
from planner.solvers.formation_climb import climb_formations
from planner.solvers.list_scheduling import greedy_routes
from planner.solvers.local_search import improve
from planner.solvers.placement import place_at
from planner.solvers.scoring import QueuedScorer

EXPERTS = ("search", "milp")


def expert_plan(state: SwarmState, search_moves: int = SEARCH_MOVES, expert: str = "search",
                milp_nodes: int = 50, formation_rounds: int = 1) -> SlotPlan:
    """The expert's plan: the best formation of a ``formation_rounds`` hill climb, then its placement."""
    _, pos = climb_formations(state, rounds=formation_rounds, keep=1)[0]
    if expert == "milp":
        p = place_at(state, pos, search_moves, node_limit=milp_nodes)
        if p.feasible:
            return SlotPlan(pos, p.routes)
    scorer = QueuedScorer(state, pos)
    routes, _ = improve(scorer, greedy_routes(state, pos), moves=search_moves)
    if not scorer.feasible(routes):
        routes = greedy_routes(state, pos)
    return SlotPlan(pos, routes)


def replay(state: SwarmState, plan: SlotPlan, view=PlainView, start: int = 0, stop: int | None = None):
    """(obs, mask, action, reward) for every step of ``plan`` in the per-layer formulation, from
    step ``start`` on (the steps before it are taken, not recorded) and before step ``stop``."""
    s = view.new_session(state)
    out = []
    order = in_fifo_order(state.requests)
    actions = [plan.positions[u] for u in s.ids]
    actions += [s.slot_of[u] for r in order for u in plan.routes[r.request_id]]
    for k, a in enumerate(actions[:stop]):
        mask = view.mask(s)
        if not mask[a]:  # expert step the masks forbid (look-ahead is stricter): take the policy-safe one
            a = int(np.flatnonzero(mask)[0])
        if k < start:
            s.step(a)
            continue
        obs = view.observe(s, mask)
        out.append((obs, mask, a, s.step(a)))
    return out


def returns_to_go(rewards, gamma: float = 0.99) -> list[float]:
    g, ret = 0.0, []
    for r in reversed(rewards):
        g = r + gamma * g
        ret.append(g)
    return ret[::-1]


def collect(scenario, n_slots: int, seed: int, roster=None, progress=None, search_moves: int = SEARCH_MOVES,
            expert: str = "search", sample=None, view=PlainView, formation_rounds=lambda state: 1):
    """Expert steps over ``n_slots`` random slots (``sample(rng)`` draws one; default
    :func:`~planner.evaluation.episodes.sample_slot` of ``scenario``)."""
    rng = np.random.default_rng([seed, 99])
    sample = sample or (lambda g: sample_slot(scenario, g, roster=roster))
    obs, masks, acts, rtg = [], [], [], []
    for k in range(n_slots):
        state = sample(rng)
        plan = expert_plan(state, search_moves, expert, formation_rounds=formation_rounds(state))
        steps = replay(state, plan, view)
        for (o, m, a, _), G in zip(steps, returns_to_go([st[3] for st in steps])):
            obs.append(o)
            masks.append(m)
            acts.append(a)
            rtg.append(G)
        if progress:
            progress(k + 1, n_slots)
    return (np.array(obs, np.float32), np.array(masks, bool), np.array(acts, np.int64), np.array(rtg, np.float32))


def clone(model, data, epochs: int = 30, batch: int = 256, lr: float = 1e-3, seed: int = 0, groups=None) -> float:
    """Fit the actor to the expert's actions and the critic to returns; returns the final accuracy.

    ``groups`` (one label per step): batches are drawn within a group (e.g. observations with as
    many candidate rows), in shuffled order."""
    import torch

    obs, masks, acts, rtg = (torch.as_tensor(x) for x in data)
    policy = model.policy
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    n = len(acts)
    labels = np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups)
    members = [torch.as_tensor(np.flatnonzero(labels == g)) for g in np.unique(labels)]
    for _ in range(epochs):
        chunks = []
        for m in members:
            perm = m[torch.randperm(len(m), generator=gen)]
            chunks += [perm[s:s + batch] for s in range(0, len(perm), batch)]
        for k in torch.randperm(len(chunks), generator=gen).tolist():
            idx = chunks[k]
            features = policy.extract_features(obs[idx])
            latent_pi, latent_vf = policy.mlp_extractor(features)
            logits = policy.action_net(latent_pi).masked_fill(~masks[idx], -1e8)
            loss = torch.nn.functional.cross_entropy(logits, acts[idx])
            loss = loss + 0.5 * torch.nn.functional.mse_loss(policy.value_net(latent_vf).squeeze(-1), rtg[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    right = 0
    with torch.no_grad():
        for m in members:
            for s in range(0, len(m), 4096):
                idx = m[s:s + 4096]
                latent_pi, _ = policy.mlp_extractor(policy.extract_features(obs[idx]))
                pred = policy.action_net(latent_pi).masked_fill(~masks[idx], -1e8).argmax(-1)
                right += int((pred == acts[idx]).sum())
    return right / max(n, 1)
