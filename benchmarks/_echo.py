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
