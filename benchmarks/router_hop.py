"""What a hop through the swarm's Zenoh router costs beside a direct peer-to-peer hop.

Per payload size: a plain put from this process to an echo process, which answers each sample
with the wall-clock time it arrived (both processes on one host, one clock), so one-way is
arrival minus the put's start, and the round trip is timed here. Two ways, with the swarm's
link authentication on both and shared memory off (every byte on a TCP link, as between hosts
and across ``--hosts netns``):

- direct: this session is a peer that listens, the echo peer connects to it (the mesh's hop);
- router: both are clients of ``splitinfer hub`` started as its own process (the star's hop:
  up to the router, down to the receiver).

The added time per hop is the router's one-way median minus the direct one. Rows go to the
``router_hop`` section of RESULTS.md.

    python -m benchmarks.router_hop                       # 1 kB .. 1.6 MB, 200 puts each
    python -m benchmarks.router_hop --repeats 50 --sizes 4700,600000

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from benchmarks._echo import medians_by_size

ROOT = Path(__file__).resolve().parents[1]
SECRET = "router-hop-benchmark-secret-0123456789"
#: LeNet's frames, AlexNet's activations and input, a VGG16-sized activation
SIZES = (1_000, 4_700, 37_000, 130_000, 600_000, 1_600_000)
REPLY_TIMEOUT_S = 5.0

ECHO = r"""
import struct, sys, time, zenoh
from devices.zconf import open_session
from splitinfer.core.secret import resolve
with open_session([], [sys.argv[2]], secret=resolve(None, False), lease_s=None, shared_memory=False,
                  mode=sys.argv[1]) as s:
    pong = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = s.declare_subscriber("bench/ping", lambda sample: pong.put(struct.pack("d", time.time())))
    t0 = time.monotonic()
    while not pong.matching_status.matching and time.monotonic() - t0 < 20:
        time.sleep(0.01)
    print("ready", flush=True)
    sys.stdin.readline()
"""


def _env() -> dict:
    return {**os.environ, "SPLITINFER_SECRET": SECRET,
            "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def measure(way: str, sizes: list[int], repeats: int) -> dict[int, tuple[float, float]]:
    """Per size: (one-way, round trip) medians of ``repeats`` puts, ``way`` "direct" or "router"."""
    import zenoh

    from devices.zconf import free_tcp_port, open_session

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = []
    try:
        if way == "router":
            hub = subprocess.Popen([sys.executable, "-m", "splitinfer", "hub", "--listen", ep],
                                   stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
            procs.append(hub)
            hub.stderr.readline()  # "splitinfer hub: Zenoh router on ..."
        mode = "client" if way == "router" else "peer"
        os.environ["SPLITINFER_SECRET"] = SECRET
        from splitinfer.core.secret import resolve

        listen, connect = ([], [ep]) if way == "router" else ([ep], [])
        with open_session(listen, connect, secret=resolve(None, False), lease_s=None, shared_memory=False,
                          mode=mode) as s:
            ping = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            pong = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(8))
            echo = subprocess.Popen([sys.executable, "-c", ECHO, mode, ep], stdout=subprocess.PIPE,
                                    stdin=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
            procs.append(echo)
            out = medians_by_size(ping, pong, echo, sizes, repeats, way, REPLY_TIMEOUT_S)
            echo.stdin.close()
            echo.wait(10)
        return out
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def _size(n: int) -> str:
    return f"{n / 1e6:g} MB" if n >= 1e6 else f"{n / 1e3:g} kB"


def main(argv: list[str] | None = None) -> int:
    from benchmarks._results import Measurement, table, update_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(str(s) for s in SIZES), help="payload sizes in bytes")
    ap.add_argument("--repeats", type=int, default=200, help="puts per size and way")
    ap.add_argument("--no-write", action="store_true", help="print the table, leave RESULTS.md alone")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    m = Measurement()
    direct = measure("direct", sizes, a.repeats)
    routed = measure("router", sizes, a.repeats)
    rec = m.stop()
    rows = []
    for n in sizes:
        (d1, d2), (r1, r2) = direct[n], routed[n]
        rows.append([_size(n), f"{d1 * 1e3:.3f}", f"{r1 * 1e3:.3f}", f"{(r1 - d1) * 1e3:+.3f}",
                     f"{d2 * 1e3:.3f}", f"{r2 * 1e3:.3f}"])
    text = (f"A plain Zenoh put to an echo process on this host, {a.repeats} back to back per size after a "
            "warm-up, medians; every link password-authenticated, shared memory off (each byte on a TCP link). "
            "Direct: a peer-to-peer hop, as in a mesh. Router: both ends are clients of `splitinfer hub` in a "
            "process of its own, as in a star (`launch --router` or `--hub`): the payload goes up to the router "
            "and down to the receiver. Added per hop: router minus direct, one-way.\n\n"
            + table(["payload", "direct one-way (ms)", "router one-way (ms)", "added per hop (ms)",
                     "direct round trip (ms)", "router round trip (ms)"], rows))
    print(text)
    if not a.no_write:
        update_section("router_hop", text, measured=[rec])
    return 0


if __name__ == "__main__":
    sys.exit(main())
