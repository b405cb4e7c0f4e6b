"""Weights between SB3 models and the served numpy policies, both ways.

- The per-scenario MLP (:class:`planner.policy.networks.NumpyPolicy`): :func:`from_sb3` reads SB3's
  ``mlp_extractor.policy_net`` and ``action_net`` out, :func:`load_actor` writes them back.
- The any-swarm scorer (:class:`planner.policy.networks.AnySwarmPolicy`): :func:`scorer_from_sb3` and
  :func:`load_scorer`, over the scorer's ``pi`` (:mod:`planner.training.any_swarm_model`).
"""
from __future__ import annotations

import numpy as np

from planner.policy.networks import AnySwarmPolicy
from planner.policy.networks import NumpyPolicy


def read_linears(modules) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(weight, bias)`` of every torch ``Linear`` among ``modules``, in order, as float64 arrays."""
    import torch

    return [(m.weight.detach().cpu().numpy().astype(np.float64), m.bias.detach().cpu().numpy().astype(np.float64))
            for m in modules if isinstance(m, torch.nn.Linear)]


def copy_into_linears(modules, layers) -> None:
    """Copy numpy ``(weight, bias)`` pairs into the torch ``Linear`` modules among ``modules``, in
    order: the inverse of :func:`read_linears`; shapes must match."""
    import torch

    linear = [m for m in modules if isinstance(m, torch.nn.Linear)]
    if [tuple(m.weight.shape) for m in linear] != [tuple(w.shape) for w, _ in layers]:
        raise ValueError("the policy's layers do not match this network")
    with torch.no_grad():
        for mod, (w, b) in zip(linear, layers):
            mod.weight.copy_(torch.as_tensor(w))
            mod.bias.copy_(torch.as_tensor(b))


def from_sb3(model, sig: dict, meta: dict) -> NumpyPolicy:
    """The served MLP of an SB3 model's actor, with scenario signature ``sig`` and ``meta``."""
    pol = model.policy
    return NumpyPolicy(read_linears(pol.mlp_extractor.policy_net), read_linears([pol.action_net])[0], sig, meta)


def load_actor(model, policy: NumpyPolicy) -> None:
    """Copy ``policy``'s hidden layers and head into ``model``'s actor (same shapes): :func:`from_sb3` reversed."""
    copy_into_linears([*model.policy.mlp_extractor.policy_net, model.policy.action_net],
                      [*policy.layers, policy.head])


def scorer_from_sb3(model, header: dict) -> AnySwarmPolicy:
    """The served any-swarm scorer of an SB3 model made with
    :func:`planner.training.any_swarm_model.scorer_policy_class`."""
    return AnySwarmPolicy(read_linears(model.policy.mlp_extractor.pi), header)


def load_scorer(model, policy: AnySwarmPolicy) -> None:
    """Set the SB3 scorer's actor to ``policy``'s weights (the inverse of :func:`scorer_from_sb3`)."""
    copy_into_linears(model.policy.mlp_extractor.pi, policy.layers)
