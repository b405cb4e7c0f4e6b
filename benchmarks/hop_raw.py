"""The raw rungs of the hop ladder (:mod:`benchmarks.hop_overhead`): what a hop costs without the
runtime. Per payload: serialising in-process, the frame's seal and verification (beside
HMAC-SHA256), and a plain Zenoh put to another process on loopback, back to back and after an
idle gap, with its round trip.
"""
from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchmarks._echo import stop_echo, timed_put

#: the checkout whose ``devices`` the echo process imports
ROOT = Path(__file__).resolve().parents[1]

ECHO = r"""
import struct, sys, time, zenoh
from devices.zconf import peer_config
with zenoh.open(peer_config([], [sys.argv[1]])) as s:
    pong = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)

    def on_ping(sample):  # in Zenoh's receiving thread, as the runtime handles activation chunks
        got = time.time()  # the payload is here: the runtime hop's receiver side starts the same way
        pong.put(struct.pack("d", got))

    sub = s.declare_subscriber("bench/ping", on_ping)
    t0 = time.monotonic()
    while not pong.matching_status.matching and time.monotonic() - t0 < 20:
        time.sleep(0.01)  # a reply put before the bench's subscriber is known would be lost
    print("ready", flush=True)
    sys.stdin.readline()  # until the bench closes our stdin
"""


def in_process(shape, repeats: int) -> float:
    import torch

    from splitinfer.core.wire import bytes_tensor, tensor_bytes

    x = torch.randn(shape)
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        dtype, shp, data = tensor_bytes(x)
        bytes_tensor(dtype, shp, data)  # a frame in one chunk: the tensor over its bytes
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])  # the first is a warm-up


def mac_s(nbytes: int, repeats: int) -> tuple[float, float]:
    """Medians of one frame's seal (sender) plus its verification (receiver), in-process: the
    tree's own seal (:mod:`splitinfer.core.auth`), and HMAC-SHA256 over the same bytes (the first seal's
    MAC), for comparison."""
    import hashlib
    import hmac

    from splitinfer.core.auth import Signer, Verifier

    secret = b"s" * 32
    signer, verifier = Signer(secret, 1, "bench"), Verifier(secret, run="bench")
    payload, body = os.urandom(nbytes), b"h" * 200
    verifier.open(signer.seal(body, payload), payload)  # warm-up
    ours, sha = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        verifier.open(signer.seal(body, payload), payload)
        t1 = time.perf_counter()
        for _side in range(2):
            h = hmac.new(secret, body, hashlib.sha256)
            h.update(payload)
            h.digest()
        t2 = time.perf_counter()
        ours.append(t1 - t0)
        sha.append(t2 - t1)
    return statistics.median(ours), statistics.median(sha)


#: a raw put whose reply has not come after this long is left out
REPLY_TIMEOUT_S = 5.0
#: the idle gap before a raw put is the swarm's, but no longer than this (past ~50 ms it changed
#: nothing here, and each put of the ladder waits it)
MAX_IDLE_S = 0.1


def raw_zenoh(sizes: dict, repeats: int, idle: dict | None = None) -> dict:
    """Per size: (one-way, round trip, one-way after an idle gap) medians of a plain put to another
    process on loopback; ``idle``: the gap per size in seconds (no idle rung where missing)."""
    import torch
    import zenoh

    from devices.shm import ShmPool
    from devices.worker_env import worker_env
    from devices.zconf import free_tcp_port, peer_config

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    out = {}
    pool = ShmPool()  # the runtime's own send path for large payloads (a plain put below 64 kB)
    pool.reserve(max(4 * math.prod(shape) for shape in sizes.values()) if sizes else 0)
    with zenoh.open(peer_config([hub])) as s:
        ping = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pong = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(8))
        echo = subprocess.Popen([sys.executable, "-c", ECHO, hub], stdout=subprocess.PIPE, stdin=subprocess.PIPE,
                                text=True, env=worker_env(), cwd=ROOT)
        try:
            echo.stdout.readline()
            deadline = time.monotonic() + 20
            while not ping.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            def put(payload: bytes):
                """(one-way, round trip) of one put, or None: no reply came."""
                return timed_put(ping, pong, pool.payload(payload), REPLY_TIMEOUT_S, poll_s=0.0001)

            for name, shape in sizes.items():
                payload = torch.randn(shape).numpy().tobytes()
                hot = [put(payload) for _ in range(repeats + 3)][3:]  # the first three: a warm-up
                gap = (idle or {}).get(name)
                slept = []
                for _ in range(repeats if gap is not None and None not in hot else 0):
                    time.sleep(gap)  # both processes idle, as a swarm's receiver was before its hop
                    slept.append(put(payload))
                if None in hot or None in slept:  # a reply that never came: shown as "no reply"
                    out[name] = (None, None, None)
                    continue
                out[name] = (statistics.median(t for t, _ in hot), statistics.median(r for _, r in hot),
                             statistics.median(t for t, _ in slept) if slept else None)
        finally:
            from devices.cleanup import own_segments

            segments = own_segments() | own_segments(echo.pid)  # Zenoh leaves them behind at exit
            stop_echo(echo)
    from devices.cleanup import remove_segments

    remove_segments(segments, only_unmapped=True, skip_self=True)  # no later session in this process needs ours
    return out

