"""Planners of one's own: loaded from a file, a module or an installed package's entry point, run
on a live swarm, and their bad plans refused slot by slot (docs/planners.md)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "planners" / "nearest.py"
NEAREST = f"{EXAMPLE}:NearestPlanner"
USER_DIR = ROOT / "tests" / "user_planners"  # the broken planner's folder, outside the package

#: a fast channel: greedy moves the layers off the slow camera UAV, nearest keeps them on it
FAST = {"net": "lenet", "uavs": 3, "requests": 6, "slots": 2, "seed": 2, "channel.bandwidth_hz": 1e9}
#: slots 2 and 4 of this workload have requests, so their broken plans are refused
BROKEN_RUN = {"net": "lenet", "uavs": 3, "requests": 12, "slots": 6, "seed": 1}


def splitinfer(*args: str, cwd: Path = ROOT, path: tuple = (), timeout: float = 240) -> subprocess.CompletedProcess:
    """``python -m splitinfer ARGS`` from the source tree, with ``path`` on PYTHONPATH too."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *map(str, path)]), "COLUMNS": "160"}
    return subprocess.run([sys.executable, "-m", "splitinfer", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=cwd)


def flags(overrides: dict) -> list[str]:
    out = []
    for key, value in overrides.items():
        out += ["--set", f"{key}={value}"] if "." in key else [f"--{key}", str(value)]
    return out


def offline_routes(make, overrides: dict) -> dict[int, list[int]]:
    """The routes the planner ``make(scenario)`` gives every request of the seeded workload, on the
    cost model alone."""
    from planner.evaluation.episodes import run_planner
    from splitinfer.core.config import resolve_scenario

    s = resolve_scenario(overrides=overrides)
    return {r.request_id: list(p.routes[r.request_id]) for st, p, _ in run_planner(make(s), s) for r in st.requests}


def example_class():
    """NearestPlanner imported from its file here, not through the loader under test."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("nearest_here", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.NearestPlanner


def test_example_planner_from_a_file_runs_on_a_live_swarm_bitwise(tmp_path):
    from planner.planners.greedy import GreedyPlanner

    expected = offline_routes(example_class(), FAST)
    assert expected != offline_routes(GreedyPlanner, FAST)  # so the routes below are nearest's, not greedy's
    out = tmp_path / "run.json"
    r = splitinfer("launch", *flags(FAST), "--planner", NEAREST, "--record", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(out.read_text())
    assert [x["status"] for x in d["requests"]] == ["completed"] * FAST["requests"]
    assert all(x["matches_reference"] for x in d["requests"])
    assert {x["id"]: x["route"] for x in d["requests"]} == expected
    assert d["summary"]["plans_refused"]["count"] == 0


def test_a_broken_planners_bad_slots_are_refused_and_counted_and_the_rest_run(tmp_path):
    sys.path.insert(0, str(USER_DIR))
    try:
        from broken import BROKEN
    finally:
        sys.path.remove(str(USER_DIR))
    out = tmp_path / "run.json"
    r = splitinfer("launch", *flags(BROKEN_RUN), "--devices", str(_tiny_devices(tmp_path)),
                   "--planner", "broken:BrokenPlanner",
                   "--record", str(out), path=(USER_DIR,), cwd=tmp_path)
    assert r.returncode == 1, r.stderr[-2000:]  # some requests failed, none crashed the run
    d = json.loads(out.read_text())
    refused = d["summary"]["plans_refused"]
    assert refused["count"] == len(BROKEN)
    assert refused["by_kind"] == {k: 1 for k in BROKEN.values()}
    assert [s["slot"] for s in refused["slots"]] == sorted(BROKEN)
    by_slot: dict[int, list[dict]] = {}
    for x in d["requests"]:
        by_slot.setdefault(x["slot"], []).append(x)
    assert by_slot.get(2) and by_slot.get(4), "the workload changed: slots 2 and 4 need requests"
    for slot, recs in by_slot.items():
        for x in recs:
            if slot in BROKEN:
                assert x["status"] == "failed" and x["reason"].startswith(f"slot {slot + 1}: plan refused: "), x
            else:
                assert x["status"] == "completed" and x["matches_reference"], x
    reasons = [s["reason"] for s in refused["slots"]]
    assert "UAV 0 holds 248.0 kB of layers, cap 200.0 kB" in reasons[1]
    assert "share cell" in reasons[0] and "has no route" in reasons[2]
    assert "plans refused (slots)" in r.stdout


@pytest.mark.parametrize("planner, says", [
    ("RaisingPlanner", "the planner raised ValueError: no plan for this slot"),
    ("NoPlanPlanner", "the planner returned NoneType, not a SlotPlan"),
])
def test_a_planner_that_raises_or_returns_no_plan_loses_its_slot_not_the_run(planner, says, tmp_path):
    sys.path.insert(0, str(USER_DIR))
    try:
        from broken import RAISES
    finally:
        sys.path.remove(str(USER_DIR))
    out = tmp_path / "run.json"
    r = splitinfer("launch", *flags(BROKEN_RUN), "--planner", f"broken:{planner}", "--record", str(out),
                   path=(USER_DIR,), cwd=tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    d = json.loads(out.read_text())
    assert d["summary"]["plans_refused"]["by_kind"] == {"plan": 1}
    recs = d["requests"]
    assert any(x["slot"] == RAISES for x in recs) and len(recs) == BROKEN_RUN["requests"]
    for x in recs:
        if x["slot"] == RAISES:
            assert x["status"] == "failed", x
            assert x["reason"] == f"slot {RAISES + 1}: plan refused: {says}"
        else:
            assert x["status"] == "completed" and x["matches_reference"], x


def _tiny_devices(tmp_path: Path) -> Path:
    """A device kind with 200 kB of weight memory: LeNet's 248 kB fit three of them, not one."""
    kind = tmp_path / "tiny.toml"
    kind.write_text("[device_kinds.tiny]\nmults_per_s = 5.6e8\nmemory_bytes = 200000\n")
    return kind


def test_bench_under_loadgen_refuses_a_broken_planners_bad_slots_and_answers_every_query(tmp_path):
    """Online (LoadGen issues the queries), a bad plan is refused as offline: what arrives in its
    slot fails with the reason, the UAVs stay put, the run goes on, and LoadGen hears of every query."""
    pytest.importorskip("mlperf_loadgen")
    sys.path.insert(0, str(USER_DIR))
    try:
        from broken import BROKEN
    finally:
        sys.path.remove(str(USER_DIR))
    r = splitinfer("bench", *flags(BROKEN_RUN), "--slot-s", "0.02", "--devices", str(_tiny_devices(tmp_path)),
                   "--planners", "broken:BrokenPlanner", "--loadgen", "--loadgen-scenario", "server", "--json",
                   "--out", str(tmp_path / "out"), path=(USER_DIR,), cwd=tmp_path)
    assert r.returncode == 1, r.stderr[-2000:]  # some requests failed, none crashed the run
    row = json.loads(r.stdout)["planners"][0]
    run_dir = next((tmp_path / "out").iterdir())
    recs = [json.loads(line) for line in (run_dir / "requests.jsonl").read_text().splitlines()]
    lg = json.loads(next((run_dir / "loadgen").iterdir()).joinpath("loadgen.json").read_text())
    assert lg["answered"] == {"completed": row["completed"], "failed": row["failed"]}
    assert row["completed"] + row["failed"] == len(recs) >= BROKEN_RUN["requests"]
    ran = max(x["slot"] for x in recs)  # LoadGen, not our schedule, decides how many slots the run takes
    assert ran >= 2 and row["plans_refused"] == sum(1 for k in BROKEN if k <= ran)
    assert {x["slot"] for x in recs if x["status"] == "failed"} <= set(BROKEN)
    for x in recs:
        if x["slot"] in BROKEN:
            assert x["status"] == "failed" and x["reason"].startswith(f"slot {x['slot'] + 1}: plan refused: "), x
        else:
            assert x["status"] == "completed" and x["matches_reference"], x
    assert f"broken:BrokenPlanner: {row['plans_refused']} slot plan(s) refused" in (run_dir / "table.txt").read_text()


def test_plan_reports_refused_slots_without_crashing():
    r = splitinfer("plan", *flags(BROKEN_RUN), "--runs", "1", "--planners",
                   "greedy,broken:BrokenPlanner,broken:RaisingPlanner", "--json", path=(USER_DIR,))
    assert r.returncode == 0, r.stderr[-2000:]
    results = {x["planner"]: x for x in json.loads(r.stdout)["results"]}
    mine = results["broken:BrokenPlanner"]
    assert mine["refused_slots"] == 2  # the shared cell and the missing route: memory is the default devices'
    assert set(mine["refused_by"]) == {"shared_cell", "route"}
    assert mine["requests"] + mine["refused_requests"] == results["greedy"]["requests"]
    assert results["greedy"]["refused_slots"] == 0
    raising = results["broken:RaisingPlanner"]  # what it raised on one slot refuses that slot alone
    assert raising["refused_slots"] == 1 and raising["refused_by"] == {"plan": 1}
    assert raising["requests"] + raising["refused_requests"] == results["greedy"]["requests"]


@pytest.mark.parametrize("command, spec, says", [
    ("launch", "nosuch_module_xyz:Planner", "no module named 'nosuch_module_xyz'"),
    ("plan", f"{EXAMPLE}:Nope", "has no 'Nope'"),
    ("launch", "json:JSONDecoder", "JSONDecoder is not a Planner"),
    ("plan", "planner.planners.base:Planner", "does not implement decide"),
    ("bench", "no/such/file.py:X", "no file"),
    ("plan", "nosuch", "unknown planner 'nosuch'"),
])
def test_a_planner_that_cannot_load_is_one_line_before_any_work(command, spec, says, tmp_path):
    where = {"launch": ["--planner", spec, "--record", str(tmp_path / "x.json")],
             "plan": ["--planners", spec, "--runs", "1", "--record", str(tmp_path / "x.json")],
             "bench": ["--planners", spec, "--out", str(tmp_path / "runs")]}[command]
    r = splitinfer(command, "--net", "lenet", "--uavs", "3", *where, timeout=60)
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and says in err, err
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "runs").exists()


def test_a_planner_file_that_raises_on_import_is_one_line(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("raise RuntimeError('half-written')\n")
    r = splitinfer("plan", "--net", "lenet", "--runs", "1", "--planners", f"{bad}:Mine")
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and "RuntimeError: half-written" in err, err


def test_an_installed_package_adds_a_planner_name_by_entry_point(tmp_path):
    site = tmp_path / "site"
    (site / "my_planners-0.1.dist-info").mkdir(parents=True)
    (site / "my_planners-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: my-planners\nVersion: 0.1\n")
    (site / "my_planners-0.1.dist-info" / "entry_points.txt").write_text(
        "[splitinfer.planners]\nnearest = my_nearest:NearestPlanner\n")
    (site / "my_nearest.py").write_text(EXAMPLE.read_text())
    r = splitinfer("plan", "--net", "lenet", "--uavs", "3", "--runs", "1", "--planners", "greedy,nearest", "--json",
                   path=(site,))
    assert r.returncode == 0, r.stderr[-2000:]
    assert [x["planner"] for x in json.loads(r.stdout)["results"]] == ["greedy", "nearest"]
    r = splitinfer("plan", "--net", "lenet", "--runs", "1", "--planners", "nearst", path=(site,))
    assert r.returncode == 2 and "installed: nearest" in r.stderr


def test_the_docs_page_shows_the_tested_example_verbatim():
    page = (ROOT / "docs" / "planners.md").read_text()
    assert f"```python\n{EXAMPLE.read_text()}```" in page
