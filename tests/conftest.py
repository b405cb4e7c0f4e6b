"""Shared fixtures: real swarms of worker processes, started once per test module and always stopped."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The tests that stop a launch or a training run with SIGINT stand in for Ctrl-C at a terminal. A
# shell that starts pytest in the background hands it SIGINT ignored, and every child it execs
# would inherit that and never see the signal; a handler (not an ignore) is reset for them on exec.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True, scope="session")
def _no_zenoh_segment_left():
    """Sessions the tests open in this process leave Zenoh segments behind: removed at exit."""
    from devices.cleanup import remove_own_segments_at_exit

    remove_own_segments_at_exit()
    yield


def needs_root_with(*tools: str, reason: str):
    """Skip unless running as root with every one of ``tools`` on the PATH (network namespaces,
    shaping and captures need both; CI runs as root and installs them)."""
    return pytest.mark.skipif(os.geteuid() != 0 or not all(shutil.which(t) for t in tools), reason=reason)


def alive(pid: int) -> bool:
    """True if ``pid`` is still a running (non-zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ", 1)[1][0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def launch_under_attack(tmp: Path, secret: str, uavs: int, *flags: str) -> tuple[subprocess.Popen, Path, Path]:
    """A LeNet launch to attack: 60 requests over 30 one-second slots (random planner, F = 1, seed
    4) with ``secret`` in a file and ``flags`` added, spawned workers (whose flags :func:`hub_of`
    reads), in a process session of its own; (the process, its run file, the secret's file)."""
    secret_file = tmp / "secret"
    secret_file.write_text(secret)
    out = tmp / "run.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("SPLITINFER_SECRET", None)
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", str(uavs),
                             "--requests", "60", "--slots", "30", "--slot-s", "1", "--planner", "random",
                             "--time-dilation", "1", "--seed", "4", "--secret-file", str(secret_file),
                             "--record", str(out), "--start-method", "spawn", *flags],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    return proc, out, secret_file


def hub_of(pid: int, secret: str, timeout: float = 120.0) -> str:
    """The hub endpoint a worker of launch ``pid`` connects to, read from its command line (which
    never holds ``secret``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
        for k in kids:
            try:
                cmd = open(f"/proc/{k}/cmdline").read().split("\0")
            except OSError:
                continue
            if "--connect" in cmd:
                assert secret not in " ".join(cmd)  # the secret is never on a command line
                return cmd[cmd.index("--connect") + 1]
        time.sleep(0.2)
    raise AssertionError("no worker started")


def until_first_slot(proc: subprocess.Popen, timeout: float = 150.0) -> None:
    """Read a launch's progress until its first slot starts (or it ends)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if "slot 1/" in line or not line:
            return


def unsplit_classes(reqs: list[dict], seed: int) -> list[int]:
    """The class the unsplit LeNet decides for each request's image (a run file's requests)."""
    import torch

    from splitinfer.core.images import image_set
    from splitinfer.core.split_net import build_split_net

    images = image_set("lenet", seed).images
    net = build_split_net("lenet", seed, None)
    with torch.inference_mode():
        return [int(net.reference(images[r["image"]]).argmax()) for r in reqs]


def exact_across_namespaces(result, requests: int) -> None:
    """A run across namespaces that lost nothing: every request completed with the unsplit model's
    logits, each hop's bytes counted equal by its sender and its receiver and equal to the
    prediction, and the hub listening on the run's bridge."""
    s, h = result.summary, result.summary["hosts"]
    assert s["completed"] == requests, s["failure_reasons"]
    assert all(r.matches_reference for r in result.records)
    for r in result.records:
        assert r.bytes_sent == r.bytes_received and len(r.bytes_sent) >= 1
    assert s["shared_bytes_sent"] == s["shared_bytes_received"] == s["shared_bytes_predicted"]
    assert h["hosts"] == "netns" and result.config["hub"].startswith(f"tcp/{h['subnet'].rsplit('.', 1)[0]}.1:")


def stop_all(procs) -> None:
    """Every process here ends: asked with SIGTERM, killed after 10 s."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def kill_leftovers(proc: subprocess.Popen, workers) -> None:
    """SIGKILL a launch started with start_new_session=True (its process group) and its workers."""
    import os
    import signal

    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for p in workers:
        if alive(p):
            os.kill(p, signal.SIGKILL)

def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (children, their children, ...)."""
    out, todo = [], [pid]
    while todo:
        parent = todo.pop()
        kids = subprocess.run(["pgrep", "-P", str(parent)], capture_output=True, text=True).stdout.split()
        out += [int(k) for k in kids]
        todo += [int(k) for k in kids]
    return out


def launch_until_first_slot(*args: str) -> subprocess.Popen:
    """``python -m splitinfer launch ARGS`` in its own session, returned once slot 1 has started."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        lines.append(line)
        if "slot 1/" in line or not line:
            break
    if not any("slot 1/" in ln for ln in lines):
        proc.kill()
        proc.wait()
        raise AssertionError("".join(lines)[-2000:])
    return proc


def wait_gone(pids, timeout: float) -> list[int]:
    """Wait (on the kernel's exit events, not by sleeping) until every pid has exited; the ones left."""
    import select

    left = []
    for pid in pids:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue  # already gone (and reaped)
        try:
            if not select.select([fd], [], [], timeout)[0] and alive(pid):
                left.append(pid)
        finally:
            os.close(fd)
    return left


def cli(*args: str, timeout: float = 120.0, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m splitinfer ARGS`` from the source tree and capture its output."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "160"}
    return subprocess.run([sys.executable, "-m", "splitinfer", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT, **kw)


@pytest.fixture(scope="module")
def lenet_swarm_run():
    """A 3-UAV LeNet swarm (worker subprocesses over Zenoh) running 2 slots; the run's result.

    The random planner spreads layers over UAVs, so requests cross the radio several times.
    """
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 3, "requests": 12, "slots": 2,
                                                      "slot_s": 0.02, "seed": 3})
    return run_launch(LaunchConfig(scenario, planner="random", join_timeout_s=90.0))
