"""Several UAVs per worker process, and workers forked from a fork server (devices.launcher).

A swarm whose UAVs share processes must behave exactly like one process per UAV: logits bitwise
equal to the unsplit model, every UAV's own counters, its own memory budget; and nothing the
fork server started may outlive the run, even when the coordinator is killed.
"""
from __future__ import annotations

import os
import signal
import time
from collections import Counter

import pytest

from conftest import ROOT, alive, descendants, launch_until_first_slot


@pytest.fixture(scope="module")
def grouped_run():
    """4 LeNet UAVs in 2 forked processes (2 UAVs each); the random planner sends many hops."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 4, "requests": 16, "slots": 2,
                                                      "slot_s": 0.02, "seed": 5})
    return run_launch(LaunchConfig(scenario, planner="random", swarm="t-groups", uavs_per_process=2,
                                   start_method="fork", join_timeout_s=90.0))


def test_uavs_sharing_a_process_give_the_unsplit_models_logits(grouped_run):
    pids = Counter(w["pid"] for w in grouped_run.config["workers"].values())
    assert sorted(pids.values()) == [2, 2]  # really two UAVs per process
    assert grouped_run.config["start_method"] == "fork" and grouped_run.summary["processes"] == 2
    recs = grouped_run.records
    assert len(recs) == 16
    assert all(r.status == "completed" for r in recs), [r.reason for r in recs if r.status != "completed"]
    assert all(r.matches_reference is True for r in recs)
    # some hops stay inside one process and some cross processes: both paths are exercised
    pid_of = {int(u): w["pid"] for u, w in grouped_run.config["workers"].items()}
    hops = [h for r in recs for h in r.hops if h["k"] == "tx"]
    inside = [h for h in hops if pid_of[h["from"]] == pid_of[h["to"]]]
    assert inside and len(inside) < len(hops)


def test_every_uav_of_a_group_keeps_its_own_counters(grouped_run):
    recs = grouped_run.records
    workers = grouped_run.summary["workers"]
    assert sorted(int(u) for u in workers) == [0, 1, 2, 3]  # one bye per UAV, not per process
    for u, w in workers.items():
        u = int(u)
        txs = [h for r in recs for h in r.hops if h["k"] == "tx"]
        assert w["bytes_sent"] == sum(h["bytes_sent"] for h in txs if h["from"] == u)
        assert w["bytes_received"] == sum(h["bytes_received"] for h in txs if h["to"] == u)
        cpu = [h for r in recs for h in r.hops if h["k"] == "cpu" and h["uav"] == u]
        assert w["jobs"] == len(cpu) and w["layers"] == sum(len(h["layers"]) for h in cpu)
        assert w["held_frames"] == 0


def test_compute_of_each_uav_is_throttled_to_its_own_device(grouped_run):
    from splitinfer.core.config import DEVICE_KINDS
    from splitinfer.core.costs import net_profile

    mults = {l.index: l.mults for l in net_profile("lenet").layers}
    kinds = {int(u): DEVICE_KINDS[w["device"]] for u, w in grouped_run.config["workers"].items()}
    for r in grouped_run.records:
        for h in r.hops:
            if h["k"] == "cpu":
                modeled = sum(mults[j] for j in h["layers"]) / kinds[h["uav"]].mults_per_s
                assert h["end"] - h["start"] >= modeled * 0.999


def test_no_forked_worker_survives_the_run(grouped_run):
    pids = set(w["pid"] for w in grouped_run.config["workers"].values())
    assert not [p for p in pids if alive(p)]


def test_killing_the_launcher_takes_the_fork_server_and_its_workers_with_it():
    """SIGKILL leaves the coordinator no chance to clean up: the fork server sees its stdin close."""
    proc = launch_until_first_slot("--net", "lenet", "--uavs", "3", "--uavs-per-process", "2", "--requests", "2000",
                                   "--slots", "100", "--slot-s", "1", "--start-method", "fork")
    below: list[int] = []
    try:
        below = descendants(proc.pid)
        assert len(below) == 3  # the fork server and its 2 worker processes
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and [p for p in below if alive(p)]:
            time.sleep(0.1)
        assert not [p for p in below if alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in below:
            if alive(p):
                os.kill(p, signal.SIGKILL)


def _processes_with_env(key: str, value: str) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as fh:
                    if f"{key}={value}".encode() in fh.read().split(b"\0"):
                        found.append(int(entry))
            except OSError:
                continue
    return found


def test_launch_starts_the_fork_server_first_and_stops_it_when_input_is_refused_later(tmp_path):
    """launch starts the fork server before its own imports; a check that fails after that (a
    policy for a planner that takes none) still leaves no server and no log folder behind."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    policy = tmp_path / "policy.zip"
    policy.write_bytes(b"x")
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", "3",
                          "--planner", "greedy", "--policy", str(policy)], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp)})
    assert out.returncode != 0 and "--policy is for" in out.stderr and "Traceback" not in out.stderr
    assert not list(tmp.iterdir()), "the early fork server's log folder was left behind"
    assert not _processes_with_env("TMPDIR", str(tmp)), "the early fork server outlived launch"


def test_launch_starts_the_fork_server_before_its_later_checks(tmp_path, capsys):
    """In-process: the refused launch above did start a fork server, which imports torch; taken
    once, it is the server (and folder) a swarm adopts."""
    import devices.launcher as launcher
    from splitinfer.cli import main

    policy = tmp_path / "policy.zip"
    policy.write_bytes(b"x")
    assert launcher.take_early_fork_server() is None
    assert main(["launch", "--net", "lenet", "--uavs", "3", "--planner", "greedy", "--policy", str(policy)]) == 2
    assert "--policy is for" in capsys.readouterr().err
    started = launcher._early  # what main() started and left for a swarm (or for the exit) to take
    launcher.start_fork_server_early()  # a second call starts no second server
    early = launcher.take_early_fork_server()
    try:
        assert started is not None and early is started and launcher.take_early_fork_server() is None
        logdir, server = early
        assert server.logdir == logdir.name and server.ready.wait(120), server.status()
        assert "imported torch" in server.status()
    finally:
        if early is not None:
            early[1].close()
            early[0].cleanup()
    assert early[1].server.poll() is not None and not os.path.isdir(early[0].name)


def test_plan_groups_follows_cores_memory_and_the_flag():
    from devices.grouping import MEMORY_SHARE, PROCESS_BYTES, UAV_BYTES, plan_groups

    big = 64 << 30
    assert plan_groups(range(5), cores=2, memory_bytes=big) == [[0], [1], [2], [3], [4]]
    groups = plan_groups(range(50), cores=2, memory_bytes=big)
    assert len(groups) == 8 and sorted(u for g in groups for u in g) == list(range(50))
    assert max(map(len, groups)) - min(map(len, groups)) <= 1
    tight = int((4 * PROCESS_BYTES + 50 * UAV_BYTES) / MEMORY_SHARE)
    assert len(plan_groups(range(50), cores=2, memory_bytes=tight)) == 4  # memory caps the processes
    assert plan_groups(range(5), uavs_per_process=2, cores=2, memory_bytes=big) == [[0, 1], [2, 3], [4]]
    assert plan_groups(range(3), uavs_per_process=8) == [[0, 1, 2]]


def test_a_spawned_group_gets_the_same_configuration_from_its_flags(monkeypatch):
    """SpawnLauncher passes a group as 'splitinfer worker' flags: they must parse back to it."""
    import argparse

    import devices.worker as worker
    from devices.workerconf import UavSpec, WorkerConfig
    from splitinfer.cli import worker_cmd
    from splitinfer.core.config import DEVICE_KINDS

    conf = WorkerConfig((UavSpec(3, "rpi-560"), UavSpec(4, "rpi-256", 50 << 20)), ("tcp/127.0.0.1:7000",),
                        swarm="s1", join_timeout_s=12.5)
    parser = argparse.ArgumentParser()
    worker_cmd.add_arguments(parser)
    seen = []
    monkeypatch.setattr(worker, "main", lambda c: seen.append(c) or 0)
    monkeypatch.setenv("SPLITINFER_SECRET", "s" * 40)  # what SpawnLauncher puts in the environment
    assert worker_cmd.run(parser.parse_args(conf.argv())) == 0
    got = seen[0]
    assert [u.uav_id for u in got.uavs] == [3, 4] and [u.device for u in got.uavs] == ["rpi-560", "rpi-256"]
    assert [u.memory_bytes for u in got.uavs] == [DEVICE_KINDS["rpi-560"].memory_bytes, 50 << 20]
    assert got.connect == conf.connect and got.swarm == "s1" and got.join_timeout_s == 12.5
