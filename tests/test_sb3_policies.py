"""Policies trained with stable-baselines3's own API on splitinfer/Layer-v0, saved as model.zip and
served by --policy (docs/policies.md): the same actions SB3 takes, on a live swarm, and a one-line
refusal for a zip of other spaces."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

gym = pytest.importorskip("gymnasium")
pytest.importorskip("sb3_contrib")

TRAIN = ROOT / "examples" / "policies" / "train_maskable.py"
RUN = {"net": "lenet", "uavs": 3, "requests": 6, "slots": 2, "seed": 3}


def splitinfer(*args: str, cwd: Path = ROOT, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "160"}
    return subprocess.run([sys.executable, "-m", "splitinfer", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=cwd)


def layer_env(**kwargs):
    import planner.training.registration  # noqa: F401  the documented way in

    return gym.make("splitinfer/Layer-v0", **kwargs)


def scenario(**overrides):
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario(overrides={"net": "lenet", "uavs": 3, **overrides})


@pytest.mark.parametrize("algo", ["MaskablePPO", "PPO"])
def test_a_served_zip_takes_the_actions_sb3_takes(algo, tmp_path):
    import sb3_contrib
    import stable_baselines3

    from planner.policy.serving import resolve

    env = layer_env(net="lenet", uavs=3)
    cls = getattr(sb3_contrib if algo == "MaskablePPO" else stable_baselines3, algo)
    model = cls("MlpPolicy", env, seed=1, device="cpu")  # untrained: its random weights tell copies apart
    model.save(tmp_path / "model.zip")
    path, served = resolve("ppo", scenario(), tmp_path / "model.zip")
    assert path.name == "model.zip" and served.meta["sb3_algo"] == algo
    obs, _ = env.reset(seed=5)
    steps = 0
    done = False
    while not done:
        mask = env.unwrapped.action_masks()
        kw = {"action_masks": mask} if algo == "MaskablePPO" else {}
        want, _ = model.predict(obs, deterministic=True, **kw)
        if algo == "PPO":  # PPO knows no masks; the served policy takes the best allowed action
            import torch

            with torch.no_grad():
                logits = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution.logits
            want = int(np.argmax(np.where(mask, logits.numpy()[0], -np.inf)))
        assert served.act(obs.astype(np.float64), mask) == int(want)
        obs, _, done, _, _ = env.step(int(want))
        steps += 1
    assert steps > 3


def test_a_maskable_ppo_trained_with_sb3_serves_a_live_swarm(tmp_path):
    r = subprocess.run([sys.executable, str(TRAIN), "256"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr[-2000:]
    model = tmp_path / "model.zip"
    assert model.is_file()

    expected = sb3_routes(model, scenario(requests=RUN["requests"], slots=RUN["slots"], seed=RUN["seed"]))
    out = tmp_path / "run.json"
    r = splitinfer("launch", "--net", "lenet", "--uavs", "3", "--requests", str(RUN["requests"]), "--slots",
                   str(RUN["slots"]), "--seed", str(RUN["seed"]), "--planner", "ppo-raw", "--policy", str(model),
                   "--record", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(out.read_text())
    assert [x["status"] for x in d["requests"]] == ["completed"] * RUN["requests"]
    assert all(x["matches_reference"] for x in d["requests"])
    assert {x["id"]: x["route"] for x in d["requests"]} == expected  # the zip's policy placed them


def sb3_routes(model_zip: Path, s) -> dict[int, list[int]]:
    """The routes SB3 itself gives the seeded workload's requests (``MaskablePPO.predict`` at every
    decision, UAVs where the last slot's plan put them), apart from the numpy copy served."""
    from sb3_contrib import MaskablePPO

    from planner.evaluation.episodes import workload_state
    from planner.policy.views import PlainView
    from splitinfer.core.workload import make_workload

    model = MaskablePPO.load(model_zip, device="cpu")
    w = make_workload(s, 1)
    cells, routes = dict(w.start_cells), {}
    for slot in range(s.slots):
        session = PlainView.new_session(workload_state(s, w, slot, cells), masked=True)
        while not session.done:
            mask = PlainView.mask(session)
            obs = PlainView.observe(session, mask).astype(np.float32)
            session.step(int(model.predict(obs, action_masks=mask, deterministic=True)[0]))
        plan = session.plan()
        routes.update({rid: list(r) for rid, r in plan.routes.items()})
        cells.update(plan.positions)
    return routes


def test_a_zip_of_other_spaces_is_one_line(tmp_path):
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO

    import planner.training.registration  # noqa: F401

    MaskablePPO("MlpPolicy", layer_env(scenario=scenario(**{"grid.rows": 4, "grid.cols": 4})),
                device="cpu").save(tmp_path / "grid4.zip")
    PPO("MlpPolicy", gym.make("splitinfer/Paper-v0", net="lenet", uavs=3), device="cpu").save(tmp_path / "paper.zip")
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    for name, says in (("grid4.zip", "grid4.zip was trained on other spaces: observations Box(-10.0, 10.0, (176,)"),
                       ("paper.zip", "actions MultiDiscrete"), ("junk.zip", "is not a stable-baselines3 model.zip")):
        commands = [["plan", "--runs", "1", "--planners", "ppo-raw"]]
        if name == "grid4.zip":  # launch checks the same way, before any worker starts
            commands.append(["launch", "--planner", "ppo"])
        for cmd in commands:
            r = splitinfer(*cmd, "--net", "lenet", "--uavs", "3", "--policy", str(tmp_path / name), timeout=90)
            err = r.stderr.strip()
            assert r.returncode == 2 and len(err.splitlines()) == 1 and says in err, (cmd, err)


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_training_leaves_no_log_folder_in_the_temporary_directory(tmp_path, monkeypatch, algo):
    """stable-baselines3's default logger makes an empty SB3-<date> folder in the temporary
    directory on every learn(); the models we train log nowhere."""
    import tempfile

    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.training.rl import TrainConfig, make_model

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model = make_model(TrainConfig(scenario(), algo=algo, n_steps=16, batch_size=16), DummyVecEnv([layer_env]))
    model.learn(total_timesteps=32)
    assert model.num_timesteps >= 32
    assert not list(tmp_path.glob("SB3-*"))
