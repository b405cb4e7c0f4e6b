"""``--tls`` encrypts the links: a packet capture of a swarm across network namespaces holds no
activation bytes in the clear with it, and does without it (so the search can fail).

The launch runs with ``--hosts netns`` (one namespace per UAV on a bridge the run creates;
shared memory off, so every byte crosses a kernel link); tcpdump runs inside each UAV's
namespace on its ``eth0``, the UAV's port on the bridge, and sees everything the UAV sends and
receives. The capture is searched for the raw bytes of the images the coordinator sent the
capturing UAVs (the first activation of every request), 64 bytes at a time.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, needs_root_with

needs_tcpdump = needs_root_with("ip", "tcpdump", reason="needs root, iproute2 and tcpdump (CI installs tcpdump)")
UAVS, SEED = 3, 3


def _namespaces(tag: str, n: int, timeout: float = 60.0) -> list[str]:
    from splitinfer.runtime.netns import leftovers

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        spaces = sorted(x for x in leftovers(tag) if x.startswith("splitinfer-"))
        if len(spaces) == n:
            return spaces
        time.sleep(0.05)
    raise AssertionError(f"the run's {n} namespaces did not appear")


def _captured_run(tmp, tls: bool) -> tuple[dict, bytes]:
    """A netns launch with tcpdump in every UAV namespace: its run file and the captured bytes."""
    out = tmp / f"run-{'tls' if tls else 'tcp'}.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", str(UAVS),
                             "--requests", "24", "--slots", "3", "--slot-s", "1", "--time-dilation", "1", "--planner", "random",
                             "--seed", str(SEED), "--hosts", "netns", "--record", str(out), *(["--tls"] if tls else [])],
                            env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    dumps = []
    try:
        for i, ns in enumerate(_namespaces(f"{proc.pid:x}0", UAVS)):
            path = tmp / f"{'tls' if tls else 'tcp'}-{i}.pcap"
            dumps.append((path, subprocess.Popen(["ip", "netns", "exec", ns, "tcpdump", "-i", "eth0", "-s", "0", "-U",
                                                  "-n", "-w", str(path)], stdout=subprocess.DEVNULL,
                                                 stderr=subprocess.DEVNULL)))
        _, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stderr[-2000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for _path, dump in dumps:
            if dump.poll() is None:
                dump.send_signal(signal.SIGINT)  # flushes the file
            try:
                dump.wait(timeout=10)
            except subprocess.TimeoutExpired:
                dump.kill()
                dump.wait()
    return json.loads(out.read_text()), b"".join(p.read_bytes() for p, _ in dumps if p.exists())


def _image_slices(run: dict) -> list[bytes]:
    """64-byte slices of the images the run captured, the distinctive ones (not blank background)."""
    from splitinfer.core.images import image_set

    images = image_set("lenet", SEED).images
    slices = []
    for r in run["requests"]:
        raw = images[r["image"]].numpy().tobytes()
        slices += [raw[i:i + 64] for i in range(0, len(raw) - 63, 64)
                   if len({raw[j:j + 4] for j in range(i, i + 64, 4)}) >= 8]  # 8 different pixel values or more
    return slices


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("capture")
    return {tls: _captured_run(tmp, tls) for tls in (False, True)}


def _found(run: dict, capture: bytes) -> tuple[int, int]:
    slices = _image_slices(run)
    return sum(s in capture for s in slices), len(slices)


@needs_tcpdump
def test_without_tls_the_capture_holds_the_activations_in_the_clear(captures):
    run, capture = captures[False]
    assert run["summary"]["completed"] == 24 and all(r["matches_reference"] for r in run["requests"])
    found, of = _found(run, capture)
    assert of > 100 and found > of // 2, (found, of, len(capture))  # the search finds what crossed in the clear


@needs_tcpdump
def test_with_tls_the_capture_holds_no_activation_bytes(captures):
    run, capture = captures[True]
    assert run["summary"]["completed"] == 24 and all(r["matches_reference"] for r in run["requests"])
    assert run["config"]["hub"].startswith("tls/")
    image_bytes = sum(12288 for _ in run["requests"])
    assert len(capture) > image_bytes  # the images crossed these links, encrypted
    found, of = _found(run, capture)
    assert of > 100 and found == 0, (found, of)
