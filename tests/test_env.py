"""The gym environments: both checkers pass, and masks make every violation unreachable."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from splitinfer.config import resolve_scenario
from splitinfer.plan import violations

from planner.env import LayerEnv, PaperEnv
from planner.metrics import respect


@pytest.mark.parametrize("make", [lambda: LayerEnv(net="lenet"), lambda: LayerEnv(net="alexnet", masked=False),
                                  lambda: PaperEnv(net="lenet"), lambda: PaperEnv(net="lenet", masked=True)])
def test_env_checkers_pass_without_warnings(make):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(make(), skip_render_check=True)
        sb3_check(make())


def test_registered_ids_make_envs():
    import gymnasium as gym

    import planner.env  # noqa: F401 - registers

    env = gym.make("splitinfer/Layer-v0", net="lenet")
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert gym.make("splitinfer/Paper-v0", net="lenet").action_space.nvec.tolist() == [2, 25]


def _random_masked_episode(env, seed):
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    done = False
    while not done:
        m = env.action_masks()
        if isinstance(env, PaperEnv):
            a = [rng.choice(np.flatnonzero(m[:2])), rng.choice(np.flatnonzero(m[2:]))]
        else:
            a = int(rng.choice(np.flatnonzero(m)))
        _, _, done, _, _ = env.step(a)
    state = env.state if isinstance(env, PaperEnv) else env.session.state
    return state, env.plan()


SCENARIOS = {
    "lenet": resolve_scenario(overrides={"net": "lenet"}),
    "alexnet": resolve_scenario(overrides={"net": "alexnet"}),
    # tighter: memory per request (eq. 8a literally), a mobility limit, 3 hot cells
    "alexnet-tight": resolve_scenario(overrides={"net": "alexnet", "memory_mode": "per_request",
                                                 "mobility_cells": 1, "n_hot_cells": 3}),
    "vgg16": resolve_scenario(overrides={"net": "vgg16", "requests": 15}),
}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), name=st.sampled_from(sorted(SCENARIOS)), paper=st.booleans(),
       roster=st.booleans())
def test_masks_never_allow_a_violation(seed, name, paper, roster):
    s = SCENARIOS[name]
    env = PaperEnv(s, masked=True) if paper else LayerEnv(s, masked=True, roster=(2, 7) if roster else None)
    state, plan = _random_masked_episode(env, seed)
    assert violations(state, plan) == []
    r = respect(state, plan)
    assert r.requests_ok == r.requests and r.steps_ok == r.steps


def test_unmasked_random_policy_does_violate():
    """The masks are what keeps constraints: without them a random policy breaks them."""
    env = LayerEnv(net="alexnet", masked=False)
    rng = np.random.default_rng(0)
    bad = 0
    for ep in range(10):
        env.reset(seed=ep)
        done = False
        while not done:
            _, _, done, _, _ = env.step(int(rng.integers(env.action_space.n)))
        bad += bool(violations(env.session.state, env.plan()))
    assert bad >= 5


def test_episode_return_is_minus_the_queued_latency():
    from splitinfer.plan import evaluate

    env = LayerEnv(net="alexnet")
    env.reset(seed=3)
    total, done = 0.0, False
    while not done:
        _, r, done, _, _ = env.step(int(np.flatnonzero(env.action_masks())[-1]))
        total += r
    cost = evaluate(env.session.state, env.plan())
    assert total == pytest.approx(-sum(c.predicted_s for c in cost.requests.values()) / env.session.scale, rel=1e-9)
