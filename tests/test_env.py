"""The gym environments: both checkers pass, and masks make every violation unreachable."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from splitinfer.core.config import resolve_scenario
from splitinfer.core.plan import violations

from planner.evaluation.respect import respect
from planner.training.layer_env import LayerEnv
from planner.training.paper_env import PaperEnv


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

    import planner.training.registration  # noqa: F401 - registers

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


def test_episode_return_is_minus_the_queued_latency_worked_by_hand():
    """Two LeNet requests at t = 0 both run on UAV 1 (rpi-512); A is captured by UAV 0 and must
    first cross 20 m, B is captured on UAV 1 itself. The step rewards follow the planner's
    estimate, which queues B behind A (A was placed first); the real FIFO serves B first, while
    A is still on the radio, so the slot's queued latency is B: T, A: 2T with T = c / 512e6.
    In units of one request on the fastest UAV (c / 560e6) the return is -3 * 560 / 512."""
    from splitinfer.core.costs import net_profile
    from splitinfer.core.plan import Request, SwarmState, UavState, evaluate

    from planner.policy.session import SlotSession

    s = resolve_scenario(overrides={"net": "lenet", "uavs": 2, "grid.rows": 2, "grid.cols": 2, "hot_cells": "0"})
    kinds = s.device_kinds()
    assert [k.mults_per_s for k in kinds] == [560e6, 512e6]
    profile = net_profile("lenet")
    T = profile.total_mults / 512e6
    tx = 8 * 3 * 32 * 32 * 4 / (20e6 * np.log2(1 + 0.1 * 1e-3 / 20.0**2 / 7.9e-9))  # K_0 over 20 m
    assert tx < T  # so A, arriving at tx, finds UAV 1 busy with B until T
    state = SwarmState(s, profile, 0, (UavState(0, kinds[0], 0), UavState(1, kinds[1], 1)), (0,),
                       (Request(0, 0, 0, 0.0, 0), Request(1, 1, 0, 0.0, 0)))
    session = SlotSession(state)
    total = 0.0
    for action in [0, 1] + [1] * (2 * profile.n_layers):  # cells 0 and 1, then every layer on UAV 1
        assert session.mask()[action]
        total += session.step(action)
    assert session.done
    cost = evaluate(state, session.plan())
    assert (cost.requests[1].predicted_s, cost.requests[0].predicted_s) == (pytest.approx(T), pytest.approx(2 * T))
    assert total == pytest.approx(-3 * 560 / 512, rel=1e-9)
