"""Wherever a learned planner is named, the policy file it served and what trained that file:
read from the file itself (planner.policy.files.file_history), in launch's summary and record and
in bench's table, JSON and CSV."""
from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from conftest import cli

#: a training history no bundled file has, so a line that does not read the served file cannot match it
META = {"algo": "ppo", "trainer": "dagger", "rounds": 3, "ppo_steps": 4321, "train_s": 98.6}
SAID = "DAgger imitation (3 rounds), then 4,321 PPO steps; 99 s of training"
#: the default scenario, short: requests and slots are no part of a policy's signature, so its policies serve it
FAST = ["--requests", "2", "--slots", "1"]


def default_scenario():
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario()


def served_algo(s) -> str:
    """The learned planner the default scenario has a bundled policy for (ppo where one fits)."""
    from planner.policy.serving import find_bundled

    return next(a for a in ("ppo", "imitation") if find_bundled(a, s) is not None)


def policy_with_meta(meta: dict, out):
    """The bundled policy serving the default scenario, its training meta replaced by ``meta``."""
    from planner.policy import files
    from planner.policy.serving import resolve

    s = default_scenario()
    path, policy = resolve(served_algo(s), s)
    if files.is_any_swarm(path):
        return files.save_any_swarm(dataclasses.replace(policy, header={**policy.header, "meta": meta}), out)
    return files.save(dataclasses.replace(policy, meta=meta), out)


def ppo_steps_in_header(path) -> int:
    """The PPO steps a policy file's meta records, read from its header apart from planner.policy.files."""
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(str(z["header"]))
    meta, steps = header.get("meta", {}), 0
    while meta:
        if str(meta.get("algo", "ppo")) in ("ppo", "imitation"):
            steps += int(meta.get("ppo_steps", meta.get("steps", 0)) or 0)
        meta = meta.get("start_meta")
    return steps


def test_the_history_is_the_files_own(tmp_path):
    from planner.policy.files import file_history, served_line

    path = policy_with_meta(META, tmp_path / "mine.npz")
    h = file_history(path)
    assert {k: h[k] for k in ("file", "algo", "imitation", "ppo_steps", "train_s")} == \
        {"file": "mine.npz", "algo": "PPO", "imitation": "DAgger imitation (3 rounds)", "ppo_steps": 4321,
         "train_s": 98.6}
    assert not h["bundled"] and served_line("ppo", h) == f"ppo: policy {path}, trained by {SAID}"
    cloned = policy_with_meta({"algo": "a2c", "steps": 700, "bc_accuracy": 0.9}, tmp_path / "a2c.npz")
    assert {k: file_history(cloned)[k] for k in ("algo", "imitation", "steps", "ppo_steps", "train_s")} == \
        {"algo": "A2C", "imitation": "behaviour cloning", "steps": 700, "ppo_steps": 0, "train_s": None}


def test_dagger_runs_whose_labels_a_policy_took_are_counted_once_with_their_time():
    """A run fitted on an earlier DAgger run's labels (its ``prior_runs``) counts that run and its
    wall time; a prior run whose output is the policy's start is counted by the chain, not again;
    a prior run whose time was not recorded leaves the total unknown."""
    from planner.policy.files import describe, history

    imitation = {"imitation_slots": 160, "bc_accuracy": 0.9, "ppo_steps": 0, "kept": "imitation", "train_s": 900.0}
    large = {"out": "large.npz", "train_s": 300.0, "prior_runs": []}
    mixed = {"kept": "dagger-round1", "train_s": 250.0, "start": "imitation.npz", "start_meta": imitation,
             "prior_runs": [large]}
    meta = {"kept": "dagger-round0", "train_s": 400.0, "start": "mixed.npz", "start_meta": mixed,
            "prior_runs": [large, {"out": "mixed.npz", "train_s": 250.0}]}
    h = history(meta)
    assert (h["imitation"], h["train_s"]) == ("behaviour cloning, then DAgger imitation (3 runs)", 1850.0)
    assert describe(h) == "behaviour cloning, then DAgger imitation (3 runs), no PPO steps; 1,850 s of training"
    lost = history({**meta, "prior_runs": [{"cache": "somewhere", "train_s": None}]})
    assert lost["train_s"] is None and lost["imitation"] == "behaviour cloning, then DAgger imitation (4 runs)"


def test_a_stable_baselines3_zip_says_what_it_knows_and_unknown_for_the_rest(tmp_path):
    gym = pytest.importorskip("gymnasium")
    sb3_contrib = pytest.importorskip("sb3_contrib")
    import planner.training.registration  # noqa: F401
    from planner.policy.files import file_history

    model = sb3_contrib.MaskablePPO("MlpPolicy", gym.make("splitinfer/Layer-v0", net="lenet", uavs=3), device="cpu")
    model.num_timesteps = 2048  # what learn() would have counted
    model.save(tmp_path / "model.zip")
    h = file_history(tmp_path / "model.zip")
    assert {k: h[k] for k in ("file", "algo", "imitation", "ppo_steps", "train_s")} == \
        {"file": "model.zip", "algo": "MaskablePPO", "imitation": "unknown", "ppo_steps": 2048, "train_s": None}
    assert h["trained_by"] == "stable-baselines3 MaskablePPO, 2,048 steps; imitation unknown, wall time unknown"


def test_launch_names_the_policy_file_it_served_and_its_training(tmp_path):
    path = policy_with_meta(META, tmp_path / "mine.npz")
    out = tmp_path / "run.json"
    r = cli("launch", *FAST, "--planner", "ppo", "--policy", str(path), "--record", str(out), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"ppo: policy {path}, trained by {SAID}" in r.stdout.splitlines()  # under the summary table
    d = json.loads(out.read_text())
    for where in (d["summary"]["policy"], d["config"]["policy"]):
        assert {k: where[k] for k in ("file", "algo", "imitation", "ppo_steps", "train_s")} == \
            {"file": "mine.npz", "algo": "PPO", "imitation": "DAgger imitation (3 rounds)", "ppo_steps": 4321,
             "train_s": 98.6}


def test_bench_names_the_bundled_file_each_learned_planner_served(tmp_path):
    from planner.policy.serving import find_bundled

    algo = served_algo(default_scenario())
    served = find_bundled(algo, default_scenario())
    steps = ppo_steps_in_header(served)
    r = cli("bench", *FAST, "--planners", f"{algo}-raw,greedy", "--loadgen-scenario", "offline", "--out", str(tmp_path),
            timeout=400)
    assert r.returncode == 0, r.stderr[-2000:]
    said = f"{steps:,} PPO steps" if steps else "no PPO steps"
    lines = [x for x in r.stdout.splitlines() if x.startswith(f"{algo}-raw: policy {served.name}, trained by ")]
    assert len(lines) == 1 and said in lines[0]  # under the table
    assert not any(x.startswith("greedy: policy") for x in r.stdout.splitlines())
    run_dir = next(tmp_path.iterdir())
    assert lines[0] in (run_dir / "table.txt").read_text().splitlines()
    rows = {p["planner"]: p for p in json.loads((run_dir / "summary.json").read_text())["planners"]}
    assert rows["greedy"]["policy"] is None
    assert (rows[f"{algo}-raw"]["policy"]["file"], rows[f"{algo}-raw"]["policy"]["ppo_steps"]) == (served.name, steps)
    with open(run_dir / "summary.csv") as fh:
        csv_rows = {row["planner"]: row for row in csv.DictReader(fh)}
    row = csv_rows[f"{algo}-raw"]
    assert (row["policy_file"], row["policy_ppo_steps"]) == (served.name, str(steps))
    assert csv_rows["greedy"]["policy_file"] == ""
