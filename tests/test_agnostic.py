"""The any-swarm policy: one network for every swarm size, trained through SB3, served in numpy."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from splitinfer.core.config import resolve_scenario
from splitinfer.core.errors import UserError
from splitinfer.core.plan import violations

from planner.evaluation.episodes import sample_slot
from planner.planners.registry import default_planner, make_planner, validate
from planner.policy import any_swarm
from planner.policy.files import any_swarm_path, load_any_swarm

from policy_dummies import FirstAllowed, MaskedRandom, served_mean


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from planner.training.any_swarm_trainer import AnySwarmConfig, train

    out = tmp_path_factory.mktemp("agn") / "policy.npz"
    base = resolve_scenario(overrides={"net": "lenet"})
    cfg = AnySwarmConfig(base, imitation_slots=4, expert_moves=200, bc_epochs=2, steps=256, val_slots=3, n_envs=2,
                         warmup_slots=2, paired_slots=3, ppo_min_uavs=30,
                         dagger_rounds=1, dagger_slots=2, dagger_branches=2, dagger_moves=100,
                         dagger_formation_rounds=1, dagger_cache=out.parent / "dagger", dagger_min_uavs=(45,))
    train(cfg, out, log=lambda msg: None)
    return base, out


def test_dagger_round_labels_swarms_of_other_sizes_with_allowed_actions_and_caches_them(tiny_run):
    """The trainer's DAgger round drew its own swarms (of the round's size in the schedule: 45 UAVs
    up), labelled them with allowed actions and cached them."""
    from planner.training.dagger import load_labels

    base, out = tiny_run
    obs, masks, acts, _ = load_labels([out.parent / "dagger"])
    assert len(acts) > 0 and masks[np.arange(len(acts)), acts].all()
    assert obs.shape[1] == any_swarm.obs_size()
    sizes = set(np.round(obs[:, 7] * any_swarm.UAV_SCALE).astype(int))
    assert sizes - {base.uavs} and min(sizes) >= 45  # swarms drawn, not the base's, as the schedule says
    meta = load_any_swarm(out).header["meta"]
    assert meta["kept"] in ("imitation", "ppo", "dagger-round0") and meta["val_slots"] == 3
    assert meta["cover"] == {k: list(v) for k, v in any_swarm.COVER.items()}
    ppo = next(t for t in meta["tried"] if t["step"] == "ppo")  # PPO is tried, and kept only if paired-faster
    assert ppo["paired_vs_start"]["slots"] == 3 and ppo["ppo_steps"] == 256
    assert ppo["paired_vs_start"]["ci95"][1] < 0 or meta["kept"] != "ppo"
    assert [t["step"] for t in meta["tried"]] == ["imitation", "ppo", "dagger-round0"]


def test_dagger_without_a_cache_leaves_no_labels_behind(tmp_path, monkeypatch):
    """DAgger rounds run without --dagger-cache keep their labels in a scratch folder that goes
    when training ends: nothing is left in the temporary directory."""
    import tempfile

    from planner.training.any_swarm_trainer import AnySwarmConfig, train

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    cfg = AnySwarmConfig(resolve_scenario(overrides={"net": "lenet"}), imitation_slots=2, expert_moves=50,
                         bc_epochs=1, val_slots=2, n_envs=1, dagger_rounds=1, dagger_slots=1, dagger_branches=1,
                         dagger_moves=50)
    meta = train(cfg, tmp_path / "policy.npz", log=lambda msg: None)
    assert [t["step"] for t in meta["tried"]] == ["imitation", "dagger-round0"]
    assert not [p for p in scratch.iterdir() if p.name.startswith(("any-swarm-dagger-", "SB3-"))]


def test_going_on_from_a_policy_of_a_narrower_range_is_refused(tmp_path):
    """The trainer draws swarms from, and writes, the full range: going on from VGG16's policy
    (3-20 UAVs) would claim 3-50 for it, so it is refused before any work and nothing is written."""
    from planner.training.any_swarm_trainer import AnySwarmConfig, train

    cfg = AnySwarmConfig(resolve_scenario(overrides={"net": "vgg16"}), start=any_swarm_path("imitation", "vgg16"),
                         dagger_rounds=1)
    with pytest.raises(UserError, match=r"covers \{'uavs': \[3, 20\]"):
        train(cfg, tmp_path / "policy.npz", log=lambda msg: None)
    assert not list(tmp_path.iterdir())


def test_formation_expert_labels_cells_no_worse_than_the_policys():
    """DAgger's positioning labels (``formation``): a hill climb from the policy's own formation,
    never worse by the climb's own score, and exactly the cells the positioning rows are labelled with."""
    from planner.policy.serving import run_policy
    from planner.solvers.list_scheduling import greedy_routes
    from planner.solvers.scoring import QueuedScorer
    from planner.training.any_swarm_trainer import expert_formation
    from planner.training.dagger import label_slot

    s6 = resolve_scenario(overrides={"net": "lenet", "uavs": 6})
    policy = load_any_swarm(any_swarm_path("imitation", "lenet"))
    rng = np.random.default_rng(12)
    chosen = []

    def formation(state, pos):
        got = expert_formation(state, pos, rounds=1)
        chosen.append((state, dict(pos), got))
        return got

    for _ in range(3):
        state = sample_slot(s6, rng)
        rows = label_slot(policy, state, rng, branches=2, moves=100, view=any_swarm, formation=formation)
        st, own, got = chosen[-1]
        score = lambda p: QueuedScorer(st, p).total(greedy_routes(st, p))  # noqa: E731
        assert score(got) <= score(own) * (1 + 1e-12)
        n = len(state.uavs)
        s = any_swarm.new_session(state)
        assert [r[2] for r in rows[-n:]] == [got[u] for u in s.ids]  # positioning rows: the climbed cells
        assert own == run_policy(policy, state).plan().positions
    assert any(own != got for _, own, got in chosen)  # the climb moved some UAV: the labels are not the policy's


def test_future_and_sim_views_add_to_the_plain_rows():
    """FUTURE is PLAIN plus what is still to come: requests left after this one (global) and, per
    UAV row, later requests from that UAV arriving soon; SIM is FUTURE plus simulate's times per
    allowed UAV row; nothing extra while positioning."""
    s = resolve_scenario(overrides={"net": "lenet", "uavs": 6, "requests": 150})  # 6 a slot
    state = sample_slot(s, np.random.default_rng(3))
    assert len(state.requests) >= 3
    session = any_swarm.new_session(state)
    P, F, S = any_swarm.PLAIN, any_swarm.FUTURE, any_swarm.SIM
    left, sources = [], []
    while not session.done:
        m = any_swarm.mask(session)
        plain, fut, sim = P.observe(session, m), F.observe(session, m), S.observe(session, m)
        rows_s = sim[S.n_global:].reshape(any_swarm.MAX_CAND, S.n_cand)
        assert np.array_equal(sim[:F.n_global], fut[:F.n_global])
        assert np.array_equal(rows_s[:, :F.n_cand], fut[F.n_global:].reshape(any_swarm.MAX_CAND, F.n_cand))
        n = len(state.uavs)
        # SIM: simulate's finish of the layer on each allowed UAV row (> 0), nothing on forbidden or absent rows
        assert (rows_s[:n, F.n_cand] > 0).tolist() == ([False] * n if session.positioning else m[:n].tolist())
        assert not rows_s[n:, F.n_cand:].any()
        assert fut.shape == (F.obs_size(),) and F.obs_size() == P.obs_size() + 4 + any_swarm.MAX_CAND
        rows_p = plain[P.n_global:].reshape(any_swarm.MAX_CAND, P.n_cand)
        rows_f = fut[F.n_global:].reshape(any_swarm.MAX_CAND, F.n_cand)
        assert np.array_equal(fut[:P.n_global], plain[:P.n_global]) and np.array_equal(rows_f[:, :P.n_cand], rows_p)
        if session.positioning:
            assert not fut[P.n_global:F.n_global].any() and not rows_f[:, -1].any()
        else:
            left.append(fut[P.n_global + 3] * 10)
            sources.append(rows_f[:, -1].sum())
        session.step(int(np.flatnonzero(m)[0]))
    L = state.profile.n_layers
    n = len(state.requests)
    assert [round(x) for x in left[::L]] == list(range(n - 1, -1, -1))  # requests left after the one placed
    assert max(sources) > 0 and sources[-1] == 0


def test_positioning_rows_kept_as_uavs_are_placed_equal_the_direct_computation():
    """Columns 20 and 21 of a cell row (nearest placed UAV, mean link rate to the placed UAVs) are
    kept up to date as each UAV is placed; at every positioning step they equal the same figures
    worked out from scratch over the cells placed so far, in the order a policy places them."""
    s = resolve_scenario(overrides={"net": "lenet", "uavs": 9, "grid.rows": 6, "grid.cols": 5, "requests": 60})
    state = sample_slot(s, np.random.default_rng(4))
    session = any_swarm.new_session(state)
    dist = np.array([[state.grid.distance_m(a, b) for b in range(30)] for a in range(30)]) / state.grid.cell_m
    channel = s.channel.channel()
    rate = np.vectorize(lambda d: channel.rate_bps(max(d, 1.0) * state.grid.cell_m))(dist)
    rate /= channel.rate_bps(state.grid.cell_m)
    rng, checked = np.random.default_rng(0), 0
    while session.positioning:
        m = any_swarm.mask(session)
        rows = any_swarm.observe(session, m)[any_swarm.N_GLOBAL:].reshape(any_swarm.MAX_CAND, any_swarm.N_CAND)
        cells = list(session.placed.values())
        if cells:
            near, mean_rate = np.minimum(dist[:, cells].min(axis=1), 10.0) / 10.0, rate[:, cells].mean(axis=1)
            assert np.allclose(rows[:30, 20], near, rtol=0, atol=1e-6)
            assert np.allclose(rows[:30, 21], mean_rate, rtol=1e-6)
            checked += 1
        else:
            assert not rows[:, 20:22].any()
        session.step(int(rng.choice(np.flatnonzero(m))))
    assert checked == 8


def test_a_policy_loaded_into_the_sb3_scorer_serves_the_same_logits(tiny_run):
    from sb3_contrib import MaskablePPO

    from planner.training.any_swarm_model import AnySwarmEnv, scorer_policy_class
    from planner.training.sb3_weights import load_scorer, scorer_from_sb3

    base, path = tiny_run
    src = load_any_swarm(path)
    model = MaskablePPO(scorer_policy_class(), AnySwarmEnv(base), policy_kwargs={"ortho_init": False}, seed=1,
                        device="cpu", n_steps=64)
    load_scorer(model, src)
    back = scorer_from_sb3(model, {})
    assert all(np.allclose(w, w2) and np.allclose(b, b2) for (w, b), (w2, b2) in zip(src.layers, back.layers))


@pytest.mark.parametrize("view,hidden", [(any_swarm.PLAIN, 64), (any_swarm.FUTURE, 128), (any_swarm.SIM, 64)])
def test_numpy_forward_equals_the_trained_torch_scorer(tiny_run, view, hidden):
    """The served numpy scorer is a second implementation of the SB3 policy's logits, in either view."""
    import torch

    from planner.training.any_swarm_model import AnySwarmEnv, scorer_policy_class
    from sb3_contrib import MaskablePPO

    base, _ = tiny_run
    env = AnySwarmEnv(base, view)
    model = MaskablePPO(scorer_policy_class(view, hidden), env, policy_kwargs={"ortho_init": False}, seed=3, device="cpu",
                        n_steps=64)
    from planner.training.sb3_weights import scorer_from_sb3

    policy = scorer_from_sb3(model, {"view": view.name})
    assert policy.view is view
    obs, _ = env.reset(seed=4)
    for _ in range(15):
        m = env.action_masks()
        with torch.no_grad():
            dist = model.policy.get_distribution(torch.as_tensor(obs[None]), action_masks=m[None])
            want = dist.distribution.logits.numpy()[0]
        n = int(np.flatnonzero(m).max()) + 1
        got = policy.logits(obs, n)
        z_t = want[:n][m[:n]] - want[:n][m[:n]].max()  # log-softmax over the allowed rows
        z_n = got[m[:n]] - np.log(np.exp(got[m[:n]] - got[m[:n]].max()).sum()) - got[m[:n]].max()
        z_t = z_t - np.log(np.exp(z_t).sum())
        assert np.allclose(z_n, z_t, atol=1e-5)
        obs, _, done, _, _ = env.step(policy.act(obs, m))
        if done:
            obs, _ = env.reset()


@pytest.mark.parametrize("uavs,grid,devices", [(3, (4, 4), ("rpi-256",)), (20, (10, 10), ("rpi-560", "rpi-256")),
                                               (9, (4, 9), ("rpi-512", "rpi-560", "rpi-256")),
                                               (50, (12, 12), ("rpi-512", "rpi-256"))])
def test_one_policy_plans_any_swarm_in_its_range_within_every_cap(tiny_run, uavs, grid, devices):
    base, path = tiny_run
    s = resolve_scenario(overrides={"net": "lenet", "uavs": uavs, "grid.rows": grid[0], "grid.cols": grid[1],
                                    "devices": ",".join(devices)})
    validate(["ppo-raw", "ppo"], s, {"ppo": str(path)})
    planner = make_planner("ppo-raw", s, policy=path)
    state = sample_slot(s, np.random.default_rng(uavs))
    plan = planner.plan(state)
    assert len(plan.positions) == uavs
    assert violations(state, plan) == []


@pytest.mark.parametrize("over,why", [({"uavs": 51, "grid.rows": 8, "grid.cols": 8}, "uavs 51 outside the trained 3-50"),
                                      ({"grid.rows": 3, "grid.cols": 3}, "rows 3 outside"),
                                      ({"grid.rows": 13, "grid.cols": 5}, "rows 13 outside the trained 4-12"),
                                      ({"uavs": 8, "n_hot_cells": 7}, "hot 7 outside the trained 1-6"),
                                      ({"slot_s": 0.5}, "slot_s"),
                                      ({"net": "alexnet"}, "net 'lenet'")])
def test_a_scenario_outside_the_trained_range_is_refused_before_any_work(tiny_run, over, why):
    base, path = tiny_run
    s = resolve_scenario(overrides={"net": "lenet", **over})
    with pytest.raises(UserError, match=why):
        validate(["ppo-raw"], s, {"ppo": str(path)})


def test_sampled_training_swarms_span_the_covered_range():
    base = resolve_scenario(overrides={"net": "lenet"})
    rng = np.random.default_rng(0)
    drawn = [any_swarm.sample_scenario(base, rng) for _ in range(600)]
    uavs = [s.uavs for s in drawn]
    assert min(uavs) == any_swarm.COVER["uavs"][0] and max(uavs) == any_swarm.COVER["uavs"][1]
    assert {s.grid.rows for s in drawn} == set(range(4, 13)) and {s.grid.cols for s in drawn} == set(range(4, 13))
    assert {s.n_hot_cells for s in drawn} == set(range(1, 7))
    per_slot = [s.requests / s.slots for s in drawn if s.uavs >= 30]
    assert 3 <= min(per_slot) and max(per_slot) <= 12  # big swarms: 4 a slot as the default workload, up to 12
    assert len({s.devices for s in drawn}) > 5
    assert all(replace(s, uavs=base.uavs, grid=base.grid, devices=base.devices, n_hot_cells=base.n_hot_cells,
                       requests=base.requests) == base for s in drawn)


@pytest.mark.parametrize("net,over,seeds", [("lenet", {"uavs": 8, "grid.rows": 7, "grid.cols": 7}, (2000, 2001)),
                                            ("alexnet", {"uavs": 7, "grid.rows": 6, "grid.cols": 6,
                                                         "devices": "rpi-512,rpi-256"}, (2000, 2001)),
                                            ("vgg16", {"uavs": 8, "grid.rows": 7, "grid.cols": 7},  # 1 slot a run
                                             tuple(range(2000, 2006)))])
def test_bundled_any_swarm_policy_beats_dummies_on_a_swarm_it_never_saw(net, over, seeds):
    """On an unseen swarm (no 5-UAV policy fits), the bundled any-swarm policy's own plan is at
    least 20 % faster than the same planner with a dummy choosing."""
    s = resolve_scenario(overrides={"net": net, **over})
    planner = make_planner("imitation-raw", s)
    assert planner.path.name == f"imitation-{net}-any.npz"
    assert default_planner(s) == "imitation"  # what launch serves by default
    trained = served_mean(s, seeds, name="imitation-raw")
    for dummy in (FirstAllowed(), MaskedRandom()):
        assert trained * 1.2 < served_mean(s, seeds, dummy, name="imitation-raw"), type(dummy).__name__


def test_bundled_any_swarm_policy_beats_dummies_on_a_50_uav_swarm():
    """At the top of the range, 50 UAVs on 11x11 with 5 hot cells (a swarm no table reports), the
    bundled LeNet any-swarm policy's own plans (no search) are at least 20 % faster than the same
    planner with a dummy choosing every cell and every layer's UAV."""
    s = resolve_scenario(overrides={"net": "lenet", "uavs": 50, "grid.rows": 11, "grid.cols": 11, "n_hot_cells": 5,
                                    "devices": "rpi-560,rpi-256", "slots": 2, "requests": 16})
    planner = make_planner("imitation-raw", s)
    assert planner.path.name == "imitation-lenet-any.npz"
    trained = served_mean(s, (2000,), name="imitation-raw")
    for dummy in (FirstAllowed(), MaskedRandom()):
        assert trained * 1.2 < served_mean(s, (2000,), dummy, name="imitation-raw"), type(dummy).__name__
