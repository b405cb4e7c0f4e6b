"""Bad input is refused before any worker starts, in one line; a killed launch leaves nothing behind."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import ROOT, alive, cli, descendants, kill_leftovers


def _port_in_use():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


@pytest.mark.parametrize("case", ["vgg16-one-uav", "images-missing", "config-folder", "weights-not-checkpoint",
                                  "port-in-use"])
def test_bad_input_fails_in_one_line_before_any_worker_starts(case, tmp_path):
    args = ["launch", "--net", "lenet", "--uavs", "3", "--requests", "2", "--slots", "1", "--planner", "greedy"]
    held = None
    if case == "vgg16-one-uav":  # spawned the swarm and failed every request before
        args = ["launch", "--net", "vgg16", "--uavs", "1", "--hot-cells", "1", "--requests", "1", "--slots", "1",
                "--planner", "greedy"]
        words = "cannot run on this swarm"
    elif case == "images-missing":  # waited a minute for the workers first
        args += ["--images", str(tmp_path / "nowhere")]
        words = "--images: not a folder"
    elif case == "config-folder":  # said 'config file not found'
        args += ["--config", str(tmp_path)]
        words = "is a folder"
    elif case == "weights-not-checkpoint":  # quoted torch's mmap message
        bad = tmp_path / "w.pt"
        bad.write_bytes(b"not a checkpoint")
        args += ["--weights", str(bad)]
        words = "not a PyTorch checkpoint"
    else:  # quoted the transport's Rust source paths
        held = _port_in_use()
        args += ["--listen", f"tcp/127.0.0.1:{held.getsockname()[1]}"]
        words = "already in use"
    try:
        proc = cli(*args, timeout=120)
    finally:
        if held is not None:
            held.close()
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-1500:]
    assert words in lines[-1] and lines[-1].startswith("splitinfer launch: error:"), lines[-1]
    assert ".rs" not in proc.stderr and "Traceback" not in proc.stderr
    assert "starting" not in proc.stderr  # no worker was started
    assert len(lines) <= 2  # the error, at most after the planner notice


def _signal_launch_once(args: list[str], until: str, env: dict, settle_s: float = 0.0,
                        sig: int = signal.SIGKILL) -> None:
    """Start ``launch ARGS``, send it ``sig`` once its stderr says ``until``: within 8 s of its
    end none of its 3 workers (nor the fork server, under fork), their log folder or a Zenoh
    segment its processes mapped is left. Forked workers are the launch's grandchildren,
    spawned ones its children."""
    method = args[args.index("--start-method") + 1] if "--start-method" in args else "fork"  # the default
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", "3",
                             "--planner", "random", "--time-dilation", "1", *args],
                            env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if until in line or not line:
                break
        workers = descendants(proc.pid)
        assert len(workers) == (4 if method == "fork" else 3), line  # the fork server, and a process per UAV
        logdir = dict(kv.split("=", 1) for kv in open(f"/proc/{workers[0]}/environ").read().split("\0")
                      if "=" in kv).get("SPLITINFER_LOGDIR")
        assert logdir and os.path.isdir(logdir)
        time.sleep(settle_s)
        assert all(alive(p) for p in workers)
        segments = set()  # Zenoh shm segments this run's processes map
        for pid in [proc.pid, *workers]:
            with open(f"/proc/{pid}/maps") as fh:
                segments |= {ln.split()[-1] for ln in fh if ln.rstrip().endswith(".zenoh")}
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline and ([p for p in workers if alive(p)] or os.path.isdir(logdir)
                                               or any(os.path.exists(s) for s in segments)):
            time.sleep(0.2)
        assert not [p for p in workers if alive(p)], "workers outlived the coordinator"
        assert not os.path.isdir(logdir), "the workers' log folder was left behind"
        assert not [s for s in segments if os.path.exists(s)], "Zenoh shared-memory segments were left behind"
    finally:
        kill_leftovers(proc, workers)


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_sigkill_of_the_coordinator_leaves_no_worker_log_folder_or_segment(method):
    _signal_launch_once(["--requests", "2000", "--slots", "100", "--slot-s", "1", "--start-method", method],
                        "slot 2/", {**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["sigkill", "sigterm"])
def test_a_coordinator_killed_while_its_workers_import_torch_leaves_nothing(sig):
    """Workers whose ``import torch`` takes 60 s (tests/slow_import, as on a host at load 30):
    SIGKILL of the launch mid-start (they watch their parent from their first line) or SIGTERM
    (it stops them) leaves nothing after a few seconds (before, each lived on through its import)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests" / "slow_import"), str(ROOT)]),
           "SPLITINFER_TEST_SLOW_IMPORT_S": "60"}
    _signal_launch_once(["--requests", "3", "--slots", "1", "--start-method", "spawn", "--uavs-per-process", "1"],
                        "waiting for 3 UAV workers", env, settle_s=1.0, sig=sig)  # they are in their imports by then


def test_a_crash_while_spawning_the_workers_leaves_no_worker_or_log_folder(monkeypatch):
    """The second worker's start fails (a stand-in for fork/exec failing): the one already
    started is stopped and the swarm's log folder removed before the error reaches the caller."""
    from devices import spawn
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import Coordinator, LaunchConfig

    started, real = [], spawn.SpawnLauncher.start

    def start(self, conf, log, prefix=None, extra=()):
        if started:
            raise OSError("cannot start another process (stand-in)")
        started.append((real(self, conf, log, prefix, extra), log.parent))
        return started[-1][0]

    monkeypatch.setattr(spawn.SpawnLauncher, "start", start)
    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 3, "requests": 3, "slots": 1})
    coordinator = Coordinator(LaunchConfig(scenario, planner="greedy", uavs_per_process=1, time_dilation=1.0,
                                           start_method="spawn"))
    t0 = time.monotonic()
    with pytest.raises(OSError, match="stand-in"):
        coordinator.open()
    (worker, logdir), = started
    assert worker.poll() is not None, "the worker started before the crash outlived it"
    assert not logdir.exists(), "the swarm's log folder was left behind"
    assert time.monotonic() - t0 < 30
