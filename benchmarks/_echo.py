"""A put timed against an echo process's reply: the rung the hop benchmarks share.

The echo process answers each sample with 8 bytes, the wall-clock time (``time.time()``) the
sample reached its callback; on one host, one clock, so one-way is that time minus the time
before the put, and the round trip is timed here.
"""
from __future__ import annotations

import struct
import subprocess
import time


def timed_put(ping, pong, payload, timeout_s: float, poll_s: float = 0.00005) -> tuple[float, float] | None:
    """Put ``payload`` on publisher ``ping`` and wait for the echo's reply on subscriber ``pong``
    (a FIFO): (one-way, round trip) in seconds, or None when no reply came within ``timeout_s``."""
    t0, w0 = time.perf_counter(), time.time()
    ping.put(payload)
    while time.perf_counter() - t0 < timeout_s:
        reply = pong.try_recv()
        if reply is not None:
            return struct.unpack("d", reply.payload.to_bytes())[0] - w0, time.perf_counter() - t0
        time.sleep(poll_s)
    return None


def stop_echo(proc: subprocess.Popen) -> None:
    """The echo process ends: its stdin closed (it exits on that), killed after 10 s."""
    proc.stdin.close()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def medians_by_size(ping, pong, echo: subprocess.Popen, sizes, repeats: int, what: str,
                    timeout_s: float = 5.0) -> dict[int, tuple[float, float]]:
    """Per payload size: (one-way, round trip) medians of ``repeats`` puts of random bytes after
    five for a warm-up, once ``echo`` said it is ready and ``ping`` has matched its subscriber;
    ``what`` names the link in the error when a reply does not come."""
    import os
    import statistics

    echo.stdout.readline()
    deadline = time.monotonic() + 20
    while not ping.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    out = {}
    for n in sizes:
        payload = os.urandom(n)
        times = []
        for _ in range(repeats + 5):
            timed = timed_put(ping, pong, payload, timeout_s)
            if timed is None:
                raise RuntimeError(f"no reply within {timeout_s} s ({what}, {n} B)")
            times.append(timed)
        times = times[5:]  # the first five: a warm-up
        out[n] = (statistics.median(t for t, _ in times), statistics.median(r for _, r in times))
    return out
