"""Planners: every one gives legal plans through one interface; exact equals brute force."""
from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from splitinfer.core.config import resolve_scenario
from splitinfer.core.costs import net_profile
from splitinfer.core.errors import UserError
from splitinfer.core.plan import Request, SlotPlan, SwarmState, UavState, evaluate, violations

from planner.evaluation.episodes import run_planner, sample_slot
from planner.planners.registry import make_planner
from planner.solvers.milp import solve_placement

from policy_dummies import FirstAllowed, MaskedRandom, served_mean


def tiny_state(net="lenet", n_uavs=2, rows=2, cols=2, requests=((0, 0.0), (1, 0.0005)), slot_s=None,
               hot=(0,), memory_mode="resident"):
    over = {"net": net, "uavs": n_uavs, "grid.rows": rows, "grid.cols": cols, "hot_cells": ",".join(map(str, hot)),
            "memory_mode": memory_mode}
    if slot_s:
        over["slot_s"] = slot_s
    s = resolve_scenario(overrides=over)
    kinds = s.device_kinds()
    cells = list(hot) + [c for c in range(rows * cols) if c not in hot]
    uavs = tuple(UavState(u, kinds[u], cells[u]) for u in range(n_uavs))
    reqs = tuple(Request(k, src, 0, off, 0) for k, (src, off) in enumerate(requests))
    return SwarmState(s, net_profile(net), 0, uavs, tuple(hot), reqs)


def brute_force(state):
    """Least mean queued latency over every legal formation and every placement, by listing them."""
    ids = list(state.uav_ids)
    best = np.inf
    L = state.profile.n_layers
    for cells in itertools.permutations(range(state.grid.n_cells), len(ids)):
        pos = dict(zip(ids, cells))
        for combo in itertools.product(itertools.product(ids, repeat=L), repeat=len(state.requests)):
            plan = SlotPlan(pos, {r.request_id: c for r, c in zip(state.requests, combo)})
            if violations(state, plan):
                continue
            best = min(best, evaluate(state, plan).mean_s)
    return best


@pytest.mark.parametrize("kw", [{}, {"requests": ((1, 0.0), (1, 0.0001))}, {"net": "lenet", "slot_s": 0.0015}])
def test_exact_equals_brute_force_on_tiny_instances(kw):
    state = tiny_state(**kw)
    plan = make_planner("best-known", state.scenario).plan(state)
    assert plan.info["status"] == "exact"
    assert violations(state, plan) == []
    assert evaluate(state, plan).mean_s == pytest.approx(brute_force(state), rel=1e-12)


def test_milp_equals_brute_force_on_the_papers_objective_with_binding_caps():
    # 3 UAVs, one AlexNet request, a slot so short that no single UAV can run the whole net
    state = tiny_state("alexnet", n_uavs=3, rows=2, cols=2, requests=((2, 0.0),), slot_s=1.0)
    pos = state.positions()
    res = solve_placement(state, pos)
    ids = list(state.uav_ids)
    best = np.inf
    for route in itertools.product(ids, repeat=state.profile.n_layers):
        plan = SlotPlan(pos, {0: route})
        if not violations(state, plan):
            best = min(best, evaluate(state, plan).requests[0].isolated_s)
    assert res.status == "optimal"
    assert res.objective == pytest.approx(best, rel=1e-7)
    assert violations(state, SlotPlan(pos, res.routes)) == []
    assert len(set(res.routes[0])) > 1  # the caps forced a split


def test_exact_reports_a_bound_and_gap_where_it_cannot_enumerate():
    s = resolve_scenario(overrides={"net": "vgg16"})
    state = sample_slot(s, np.random.default_rng(5), max_requests=4)  # 4 requests: not proven in 50 moves
    plan = make_planner("best-known", s, node_limit=1, search_moves=50).plan(state)
    info = plan.info
    assert info["status"] == "best known"
    assert 0.0 < info["bound_s"] <= evaluate(state, plan).mean_s
    assert info["gap"] == pytest.approx((info["mean_s"] - info["bound_s"]) / info["mean_s"])
    assert info["mean_s"] == pytest.approx(evaluate(state, plan).mean_s, rel=1e-9)


@pytest.mark.parametrize("net", ["lenet", "alexnet"])
def test_exact_bound_is_below_every_planners_queued_total_on_every_slot(net):
    """The bound holds for any formation, so for every planner's plan of the same seeded slot."""
    s = resolve_scenario(overrides={"net": net, "requests": 12, "slots": 3})
    names = ["greedy", "random", "random+search", "static", "ppo-raw", "ppo", "search"]
    for seed in (3, 4):
        ss = replace(s, seed=seed)
        bounds = [p.info["free_bound_s"] * len(st.requests)
                  for st, p, _ in run_planner(make_planner("best-known", ss, search_moves=300), ss)]
        assert sum(bounds) > 0
        for name in names:
            for (state, plan, cost), bound in zip(run_planner(make_planner(name, ss), ss), bounds):
                total = sum(r.predicted_s for r in cost.requests.values())
                assert bound <= total * (1 + 1e-9), (name, seed, state.slot)


def test_optimal_is_refused_with_a_pointer_to_its_new_names():
    s = resolve_scenario(overrides={"net": "lenet"})
    with pytest.raises(UserError, match="now called 'search'.*'exact'"):
        make_planner("optimal", s)


@pytest.mark.parametrize("name", ["greedy", "greedy+search", "random", "random+search", "static",
                                  "static+search", "search", "best-known", "ppo"])
@pytest.mark.parametrize("net", ["lenet", "alexnet"])
def test_every_planner_gives_legal_plans_for_any_roster(name, net):
    s = resolve_scenario(overrides={"net": net})
    rng = np.random.default_rng(7)
    kw = {"node_limit": 50} if name.startswith("static") or name in ("search", "best-known") else {}
    planner = make_planner(name, s, **kw)
    for roster in (None, (3, 7)):  # default roster, then UAVs joined/left (ids not contiguous)
        state = sample_slot(s, rng, roster=roster)
        plan = planner.plan(state)
        assert plan.planner == name
        assert violations(state, plan) == [], (name, roster)


def test_greedy_keeps_paths_static_and_search_is_no_worse():
    s = resolve_scenario(overrides={"net": "alexnet", "requests": 10})
    greedy = run_planner(make_planner("greedy", s), s)
    best = run_planner(make_planner("search", s), s)
    for state, plan, _ in greedy:
        assert plan.positions == state.positions()
    g = np.mean([c.mean_s for _, _, c in greedy if c.feasible])
    o = np.mean([c.mean_s for _, _, c in best if c.feasible])
    assert o <= g + 1e-12


def test_tiny_training_run_completes_and_its_policy_loads(tmp_path):
    from planner.training.rl import TrainConfig, evaluate_policy_env, train

    s = resolve_scenario(overrides={"net": "lenet"})
    cfg = TrainConfig(s, steps=1024, imitation_slots=8, bc_epochs=2, out=tmp_path)
    run = tmp_path / "run"
    result = train(cfg, run)
    for f in ("policy.npz", "model.zip", "config.json", "reward_curve.csv", "reward_curve.png"):
        assert (run / f).is_file(), f
    ev = evaluate_policy_env(cfg, result["model"], 5, masked=True)
    assert ev["respect_requests"] == 1.0
    planner = make_planner("ppo", s, policy=run)
    state = sample_slot(s, np.random.default_rng(0))
    assert violations(state, planner.plan(state)) == []
    with pytest.raises(UserError, match="another scenario"):
        make_planner("ppo", replace(s, net="alexnet", slot_s=2.0), policy=run)


def test_train_method_dagger_runs_rounds_then_ppo_and_its_policy_serves(tmp_path, capsys):
    """`splitinfer train --method dagger`, tiny: one round of labels from the bundled policy's own
    plans, a network fitted to them, PPO steps tried, the kept policy served by `--policy RUN_DIR`."""
    import json

    from splitinfer.cli import main
    from planner.policy import files

    assert main(["train", "--net", "lenet", "--uavs", "5", "--method", "dagger", "--rounds", "1", "--round-slots", "2",
                 "--val-slots", "2", "--expert-moves", "20", "--hidden", "16", "--bc-epochs", "1", "--steps", "256",
                 "--eval-episodes", "2", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    run = Path(out["run_dir"])
    history = json.loads((run / "history.json").read_text())
    assert [h["round"] for h in history] == [0] and history[0]["labels"] > 0
    assert sorted(p.name for p in (run / "cache").glob("round0-*.npz")) == ["round0-00000.npz"]
    round0 = files.load(run / "policy-round0.npz")
    assert round0.meta["trainer"] == "dagger" and [w.shape[0] for w, _ in round0.layers] == [16, 16]
    kept = files.load(run / "policy.npz")
    assert kept.meta["ppo_tried"]["steps"] == 256 and kept.meta["ppo_steps"] in (0, 256)
    assert out["respect"]["respect_requests"] == 1.0
    s = resolve_scenario(overrides={"net": "lenet"})
    state = sample_slot(s, np.random.default_rng(3))
    assert violations(state, make_planner("ppo-raw", s, policy=run).plan(state)) == []


def test_ppo_after_imitation_starts_from_the_policy_file_exactly():
    """planner.training.finetune puts the served actor into MaskablePPO unchanged (so PPO starts where
    imitation left off): the model's actor, served again, gives the file's logits."""
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.policy.serving import resolve
    from planner.training.layer_env import LayerEnv
    from planner.training.sb3_weights import from_sb3, load_actor

    s = resolve_scenario(overrides={"net": "lenet"})
    start = resolve("imitation", s)[1]
    h = [w.shape[0] for w, _ in start.layers]
    model = MaskablePPO("MlpPolicy", DummyVecEnv([lambda: LayerEnv(s, view=start.meta.get("view", "plain"))]),
                        n_steps=64, batch_size=64, policy_kwargs={"net_arch": {"pi": h, "vf": h}}, device="cpu")
    load_actor(model, start)
    again = from_sb3(model, start.signature, {})
    session = start.view.new_session(sample_slot(s, np.random.default_rng(2)))
    for _ in range(12):
        mask = start.view.mask(session)
        obs = start.view.observe(session, mask)
        assert np.allclose(again.logits(obs), start.logits(obs), atol=1e-5)
        session.step(start.act(obs, mask))


def test_plan_says_what_trained_each_policy(capsys):
    """The planner is named for its MaskablePPO policy; `plan` says what trained the weights."""
    import json

    from splitinfer.cli import main
    from planner.policy.files import trained_by, trained_by_file

    assert trained_by({"trainer": "dagger+ppo", "rounds": 2, "ppo_steps": 32768}) == \
        "DAgger imitation (2 rounds), then 32,768 PPO steps"
    assert trained_by({"trainer": "dagger", "rounds": 4}) == "DAgger imitation (4 rounds), no PPO steps"
    assert trained_by({"steps": 60000, "kept": "imitation", "bc_accuracy": 0.9}) == "behaviour cloning, no PPO steps"
    assert trained_by({"algo": "a2c", "steps": 60000, "bc_accuracy": 0.9}) == "behaviour cloning, then 60,000 A2C steps"
    # the any-swarm trainer's runs each start from the last: their training is counted in order
    cloned = {"imitation_slots": 160, "bc_accuracy": 0.89, "ppo_steps": 0, "kept": "imitation"}
    dagger = {"imitation_slots": 0, "bc_accuracy": None, "ppo_steps": 0, "kept": "dagger-round2", "start_meta": cloned}
    assert trained_by({"imitation_slots": 0, "ppo_steps": 4096, "kept": "dagger-round0", "start_meta": dagger}) == \
        "behaviour cloning, then DAgger imitation (2 runs), then 4,096 PPO steps"
    assert "DAgger" in trained_by_file("imitation-vgg16-any.npz")
    assert main(["plan", "--net", "lenet", "--planners", "ppo-raw", "--runs", "1"]) == 0
    told = trained_by_file("ppo-lenet-5uav.npz")
    assert f"ppo: policy ppo-lenet-5uav.npz, trained by {told}" in capsys.readouterr().out
    assert main(["plan", "--net", "lenet", "--planners", "ppo-raw", "--runs", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["trained"] == {"ppo": told}


def test_bundled_policies_fit_the_default_scenarios_and_refuse_others():
    from planner.policy.serving import find_bundled

    for net in ("lenet", "alexnet", "vgg16"):
        s = resolve_scenario(overrides={"net": net})
        algo = "ppo" if net in ("lenet", "alexnet") else "imitation"
        assert find_bundled(algo, s) is not None
        make_planner(algo, s)
    # other swarms fall to the any-swarm policy where its range covers them, and are refused outside it
    assert make_planner("imitation", resolve_scenario(overrides={"net": "lenet", "uavs": 4})).path.name == \
        "imitation-lenet-any.npz"
    with pytest.raises(UserError, match="no bundled imitation policy fits this scenario.*rows 3 outside"):
        make_planner("imitation", resolve_scenario(overrides={"net": "lenet", "grid.rows": 3, "grid.cols": 3}))
    with pytest.raises(UserError, match="no bundled"):
        make_planner("ppo", resolve_scenario(overrides={"net": "lenet", "slot_s": 0.02}))


def test_plan_command_prints_results_and_rejects_bad_planners(capsys):
    import json

    from splitinfer.cli import main

    assert main(["plan", "--net", "lenet", "--planners", "ppo,ppo-raw,greedy,random", "--runs", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["planner"] for r in doc["results"]] == ["ppo", "ppo-raw", "greedy", "random"]
    assert all(r["respect_requests"] == 1.0 for r in doc["results"])
    by = {r["planner"]: r for r in doc["results"]}
    assert by["ppo"]["polish_ms_per_slot"] > 0 and by["ppo-raw"]["polish_ms_per_slot"] is None
    assert by["ppo"]["mean_s"] <= by["ppo-raw"]["mean_s"] * (1 + 1e-12)
    assert main(["plan", "--net", "lenet", "--planners", "nope"]) == 2


def _total(state, plan):
    return sum(r.predicted_s for r in evaluate(state, plan).requests.values())


def test_polish_never_worsens_a_plan_and_never_breaks_a_cap_that_held():
    from planner.solvers.local_search import polish

    s = resolve_scenario(overrides={"net": "alexnet"})
    rng = np.random.default_rng(3)
    gains = []
    for k in range(6):
        state = sample_slot(s, rng)
        plan = make_planner("random", s, seed=k).plan(state)
        assert violations(state, plan) == []
        out, info = polish(state, plan, moves=300)
        assert out.positions == plan.positions
        assert violations(state, out) == []
        assert _total(state, out) <= _total(state, plan) * (1 + 1e-12)
        assert info["polish_gain"] == pytest.approx(1 - _total(state, out) / _total(state, plan), abs=1e-9)
        gains.append(info["polish_gain"])
    assert max(gains) > 0.05  # random placements leave plenty for the search to find


def test_polish_leaves_a_plan_that_already_breaks_a_cap_alone():
    from planner.solvers.local_search import polish

    # one AlexNet slot too short for any single UAV: everything on UAV 0 breaks 8b
    state = tiny_state("alexnet", n_uavs=3, requests=((0, 0.0), (1, 0.1)), slot_s=1.0)
    plan = SlotPlan(state.positions(), {r.request_id: (0,) * state.profile.n_layers for r in state.requests})
    assert violations(state, plan)
    out, info = polish(state, plan, moves=300)
    assert out.routes == plan.routes and info["polish_skipped"] == "infeasible"


def test_ppo_polish_is_an_option_and_raw_is_the_policys_own_plan():
    s = resolve_scenario(overrides={"net": "lenet"})
    rng = np.random.default_rng(11)
    ppo, raw = make_planner("ppo", s), make_planner("ppo-raw", s)
    off = make_planner("ppo", s, polish=False)
    for _ in range(5):
        state = sample_slot(s, rng)
        a, b, c = ppo.plan(state), raw.plan(state), off.plan(state)
        assert (a.planner, b.planner) == ("ppo", "ppo-raw")
        assert b.positions == a.positions == c.positions and b.routes == c.routes  # same policy decisions
        assert "polish_s" in a.info and "polish_s" not in b.info
        assert "per_layer_s" in b.info  # its size is a benchmark figure, not a unit-test threshold
        assert violations(state, a) == []
        assert _total(state, a) <= _total(state, b) * (1 + 1e-12)
    with pytest.raises(UserError, match="polish budget"):
        make_planner("ppo", s, polish_moves=-1)


def test_dagger_expert_keeps_what_was_decided_and_never_does_worse():
    from splitinfer.core.plan import in_fifo_order

    from planner.policy.serving import run_policy
    from planner.policy.views import PlainView
    from planner.training.dagger import expert_from, label_slot

    s = resolve_scenario(overrides={"net": "lenet"})
    policy = make_planner("ppo-raw", s).policy
    rng = np.random.default_rng(21)
    L = net_profile("lenet").n_layers
    for _ in range(4):
        state = sample_slot(s, rng)
        plan = run_policy(policy, state).plan()
        order = in_fifo_order(state.requests)
        n = len(order) * L
        for decided in (0, n // 2, n):
            out = expert_from(state, plan, decided, moves=500)
            flat = [u for r in order for u in out.routes[r.request_id]]
            mine = [u for r in order for u in plan.routes[r.request_id]]
            assert flat[:decided] == mine[:decided]  # the decided layers stay
            assert out.positions == plan.positions and violations(state, out) == []
            assert _total(state, out) <= _total(state, plan) * (1 + 1e-12)
        assert _total(state, expert_from(state, plan, n, moves=500)) == pytest.approx(_total(state, plan))
        rows = label_slot(policy, state, rng, branches=3, moves=500, view=PlainView)
        assert len(rows) >= len(state.uavs) + L and all(r[1][r[2]] for r in rows)  # labels the masks allow


def test_default_planner_is_ppo_only_where_a_bundled_policy_fits():
    from planner.planners.registry import default_planner

    assert default_planner(resolve_scenario(overrides={"net": "lenet"})) == "ppo"
    assert default_planner(resolve_scenario(overrides={"net": "vgg16"})) == "imitation"  # no PPO-trained policy
    assert default_planner(resolve_scenario(overrides={"net": "lenet", "uavs": 4})) == "imitation"  # any-swarm policy
    assert default_planner(resolve_scenario(overrides={"net": "lenet", "uavs": 4, "grid.rows": 3})) == "greedy"
    assert default_planner(resolve_scenario(overrides={"net": "lenet", "slot_s": 0.02})) == "greedy"


TIMING_KEYS = {"decision_ms_per_slot", "decision_ms_per_layer", "polish_ms_per_slot"}


def test_gaps_of_planners_run_apart_equal_those_of_one_run():
    """benchmarks/planners.py runs each planner on its own and merges the rows (with_gaps): the
    gaps must be the ones a single run of all of them gives."""
    from planner.evaluation.comparison import evaluate_planners, with_gaps

    s = resolve_scenario(overrides={"net": "lenet", "requests": 9, "slots": 3})
    names, seeds = ["greedy", "greedy+search", "best-known"], [0, 1]
    kw = {"best-known": {"search_moves": 300}}

    def numbers(rows):
        return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]

    together, ref = evaluate_planners(s, names, seeds, planner_kwargs=kw)
    apart = [evaluate_planners(s, [n], seeds, planner_kwargs=kw)[0][0] for n in names]
    merged, ref_merged = with_gaps(apart)
    assert ref_merged == ref and ref is not None
    assert numbers(merged) == numbers(together)
    assert all(r["gap_to_bound"] is not None and r["gap_to_bound"] >= 0 for r in together)
    assert min(r["gap_to_best"] for r in together) == 0.0


def test_plan_command_gives_the_same_numbers_on_a_slow_machine(capsys, monkeypatch):
    """Search budgets are counts: a clock running 1000x fast (a loaded machine) changes nothing
    but the timing columns."""
    import json
    import time

    from splitinfer.cli import main

    argv = ["plan", "--net", "lenet", "--planners", "ppo,greedy+search,static+search,search,best-known", "--runs", "2",
            "--json"]

    def numbers():
        assert main(argv) == 0
        doc = json.loads(capsys.readouterr().out)
        return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in doc["results"]]

    first = numbers()
    real = time.perf_counter
    monkeypatch.setattr(time, "perf_counter", lambda: 1000.0 * real())
    assert numbers() == first


UNSEEN_SEEDS = (1000, 1001, 1002)  # workloads no policy was trained or tuned on
DUMMY_MARGIN = 0.20  # the trained policy's mean queued latency is at least 20 % below each dummy's


def nets_with_a_ppo_policy(uavs: int = 5) -> list[str]:
    """The nets with a bundled ``ppo-<net>-<uavs>uav.npz``."""
    from planner.policy import files

    return [n for n in ("lenet", "alexnet", "vgg16") if (files.POLICY_DIR / f"ppo-{n}-{uavs}uav.npz").is_file()]


@pytest.mark.parametrize("net,name", [*((n, "ppo-raw") for n in nets_with_a_ppo_policy()), ("lenet", "imitation-raw"),
                                      ("vgg16", "imitation-raw")])
def test_trained_policy_beats_dummy_policies_without_any_search(net, name):
    """ppo-raw (no search) of every net with a bundled PPO policy, and imitation-raw, against the
    same planner with its policy replaced by a dummy (the first allowed action, a random allowed
    one), on the 5-UAV scenario those policies serve; a policy that learned nothing useful cannot pass."""
    s = resolve_scenario(overrides={"net": net})
    trained = served_mean(s, UNSEEN_SEEDS, name=name)
    for dummy in (FirstAllowed(), MaskedRandom()):
        assert trained * (1 + DUMMY_MARGIN) < served_mean(s, UNSEEN_SEEDS, dummy, name=name), type(dummy).__name__


def bundled(prefix):
    from planner.policy import files

    return sorted(files.POLICY_DIR.glob(f"{prefix}-*.npz"))


def test_bundled_policies_are_named_for_what_trained_them():
    """A ppo-*.npz file has PPO steps; an imitation-*.npz file has none (imitation alone)."""
    from planner.policy.files import trained_by_file

    assert bundled("ppo") and bundled("imitation")
    for path in bundled("ppo"):
        assert "PPO steps" in trained_by_file(path) and "no PPO steps" not in trained_by_file(path), path.name
    for path in bundled("imitation"):
        assert "no PPO steps" in trained_by_file(path), path.name


def ppo_claims():
    """The bundled ppo files that say which imitation policy their PPO steps started from."""
    from planner.policy import files

    return [p for p in bundled("ppo") if "ppo_start" in files.load(p).meta] or [None]


@pytest.mark.parametrize("path", ppo_claims())
def test_a_ppo_policy_that_claims_to_beat_its_imitation_start_does(path):
    """Where a bundled ppo file says it was fine-tuned from a bundled imitation policy, its own
    plans (no search) are lower than the start's on 200 held-out slots no trainer drew or selected
    by: the whole 95 % paired interval lies above zero, so the start itself cannot pass."""
    if path is None:
        pytest.skip("no bundled ppo policy claims PPO lowered its imitation start's latency")
    from planner.evaluation.paired import paired
    from planner.policy import files
    from planner.training.held_out import test_slots

    ppo = files.load(path)
    start = files.load(files.POLICY_DIR / ppo.meta["ppo_start"])
    s = resolve_scenario(overrides={"net": ppo.signature["net"], "uavs": ppo.signature["uavs"]})
    r = paired(start, ppo, test_slots(s, 200))
    assert r["ci95_s"][0] > 0, r
