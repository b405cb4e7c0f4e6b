"""Calibration: what this host really does, as a device kind the planner can plan for.

- per-layer compute time of each net (torch, one thread: the worker's setting), timed for real;
- e_i fitted from them: the rate that makes sum_j c_j / e_i equal the measured sum (the whole
  net's time is exact; each layer's error is reported, since c_j counts multiplications and a
  host is not equally fast at every layer kind);
- the transport's throughput and per-message latency to a peer (a Zenoh echo peer: a process
  started here, or ``splitinfer calibrate --echo`` on another host);
- a memory budget for layer weights.

The result is a device kind TOML (``[device_kinds.NAME]``) that ``--devices FILE.toml`` and
``--config FILE.toml`` accept.
"""
from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass

from splitinfer.core.latency import compute_s

KEY_PING, KEY_PONG, KEY_BULK, KEY_DONE = ("splitinfer/calibrate/ping", "splitinfer/calibrate/pong",
                                          "splitinfer/calibrate/bulk", "splitinfer/calibrate/done")


@dataclass(frozen=True)
class LayerTime:
    net: str
    index: int
    name: str
    mults: int
    seconds: float  # median over the timed passes
    passes: int

    def error(self, mults_per_s: float) -> float:
        """(c_j / e_i - measured) / measured."""
        return (compute_s(self.mults, mults_per_s) - self.seconds) / self.seconds


def time_layers(net: str, min_passes: int = 5, budget_s: float = 0.5, seed: int = 0) -> list[LayerTime]:
    """Each paper layer of ``net`` timed on its real input shape: the median of at least
    ``min_passes`` passes, more while a layer has used less than ``budget_s``."""
    import torch

    from splitinfer.core.costs import net_profile
    from splitinfer.core.nets import unit_specs
    from splitinfer.core.split_net import build_unit

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        profile = net_profile(net)
        out = []
        shape = profile.input_shape
        with torch.inference_mode():
            for spec, cost in zip(unit_specs(net), profile.layers):
                unit = build_unit(spec, net, seed)
                x = torch.randn((1, *shape))
                unit(x)  # torch's first-call set-up is not the layer's cost
                times: list[float] = []
                spent = 0.0
                while len(times) < min_passes or (spent < budget_s and len(times) < 1000):
                    t0 = time.perf_counter()
                    unit(x)
                    dt = time.perf_counter() - t0
                    times.append(dt)
                    spent += dt
                out.append(LayerTime(net, cost.index, cost.name, cost.mults, statistics.median(times), len(times)))
                shape = cost.out_shape
                del unit
        return out
    finally:
        torch.set_num_threads(threads)


def fit_rate(layers: list[LayerTime]) -> float:
    """e_i such that sum c_j / e_i equals the sum of the measured times."""
    total_t = sum(l.seconds for l in layers)
    if total_t <= 0:
        raise ValueError("no measured time")
    return sum(l.mults for l in layers) / total_t


def default_memory_bytes() -> int:
    """Half of what the host has available now: the rest is for the OS, torch and activations."""
    from devices.memory import available_bytes

    available = available_bytes()
    if available is None:  # no /proc/meminfo: half of the physical memory
        available = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return available // 2


# --- transport --------------------------------------------------------------------------------

def serve_echo(listen: str, stop=None, ready=None) -> None:
    """An echo peer: answers pings and counts bulk bytes, until ``stop`` is set (or forever)."""
    import threading

    import zenoh

    from devices.zconf import peer_config

    stop = stop or threading.Event()
    counted = [0]
    with zenoh.open(peer_config([listen])) as session:
        pong = session.declare_publisher(KEY_PONG, congestion_control=zenoh.CongestionControl.BLOCK,
                                         reliability=zenoh.Reliability.RELIABLE, express=True)
        done = session.declare_publisher(KEY_DONE, congestion_control=zenoh.CongestionControl.BLOCK,
                                         reliability=zenoh.Reliability.RELIABLE, express=True)

        def on_ping(sample) -> None:
            pong.put(b"", attachment=sample.attachment.to_bytes() if sample.attachment else b"")

        def on_bulk(sample) -> None:
            att = sample.attachment.to_bytes() if sample.attachment else b""
            if att == b"end":
                done.put(str(counted[0]).encode())
                counted[0] = 0
            else:
                counted[0] += len(sample.payload.to_bytes())

        subs = [session.declare_subscriber(KEY_PING, on_ping), session.declare_subscriber(KEY_BULK, on_bulk)]
        if ready is not None:
            ready.set()
        while not stop.wait(0.2):
            pass
        del subs


@dataclass(frozen=True)
class TransportFigures:
    peer: str
    latency_s: float  # one message, one way: median round trip / 2
    latency_p95_s: float
    throughput_bps: float  # bulk bytes over the time until the peer counted them all
    pings: int
    bulk_bytes: int


def probe_transport(peer: str, pings: int = 200, bulk_bytes: int = 32 << 20, chunk: int = 65536,
                    timeout_s: float = 20.0) -> TransportFigures:
    """Round trips of empty messages and a bulk transfer to an echo peer at ``peer``."""
    import queue

    import zenoh

    from devices.transport import wait_matching
    from splitinfer.core.errors import UserError

    with zenoh.open(_connect_config(peer)) as session:
        pongs: queue.Queue = queue.Queue()
        dones: queue.Queue = queue.Queue()
        subs = [session.declare_subscriber(KEY_PONG, lambda s: pongs.put(time.perf_counter())),
                session.declare_subscriber(KEY_DONE, lambda s: dones.put((time.perf_counter(), s.payload.to_bytes())))]

        class _P:  # the shape wait_matching expects
            def __init__(self, key):
                self.key = key
                self.pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                     reliability=zenoh.Reliability.RELIABLE, express=True)

            @property
            def matching(self):
                return bool(self.pub.matching_status.matching)

        ping, bulk = _P(KEY_PING), _P(KEY_BULK)
        if wait_matching([ping, bulk], timeout_s):
            raise UserError(f"no calibrate echo peer answered at {peer} within {timeout_s:.0f} s")
        time.sleep(0.2)  # the peer's publishers back to us match too
        rtts = []
        for n in range(pings + 10):
            t0 = time.perf_counter()
            ping.pub.put(b"", attachment=str(n).encode())
            try:
                t1 = pongs.get(timeout=timeout_s)
            except queue.Empty:
                raise UserError(f"the echo peer at {peer} stopped answering") from None
            if n >= 10:  # the first round trips set up routes
                rtts.append(t1 - t0)
        payload = os.urandom(chunk)
        n_chunks = max(1, bulk_bytes // chunk)
        t0 = time.perf_counter()
        for _ in range(n_chunks):
            bulk.pub.put(payload)
        bulk.pub.put(b"", attachment=b"end")
        try:
            t1, counted = dones.get(timeout=timeout_s * 3)
        except queue.Empty:
            raise UserError(f"the echo peer at {peer} did not confirm the bulk transfer") from None
        del subs
    got = int(counted.decode())
    if got != n_chunks * chunk:
        raise UserError(f"the echo peer counted {got:,} bytes of {n_chunks * chunk:,}")
    rtts.sort()
    return TransportFigures(peer, statistics.median(rtts) / 2, rtts[int(0.95 * (len(rtts) - 1))] / 2,
                            8.0 * got / (t1 - t0), len(rtts), got)


def _connect_config(peer: str):
    from devices.zconf import peer_config

    return peer_config([], [peer])


# --- the device kind ---------------------------------------------------------------------------

def kind_toml(name: str, mults_per_s: float, memory_bytes: int, layers: list[LayerTime],
              transport: TransportFigures | None) -> str:
    """The device kind as TOML; the calibration data rides along as comments."""
    import platform

    from splitinfer.core.config import DeviceKind
    from splitinfer.core.config.kinds import kind_table

    lines = [f"# splitinfer calibrate on {platform.node()} ({platform.machine()}, {os.cpu_count()} cores), "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
             f"# nets: {', '.join(sorted({l.net for l in layers}))}; e_i = sum c_j / sum measured time",
             kind_table(DeviceKind(name, mults_per_s, int(memory_bytes))).rstrip("\n")]
    if transport is not None:
        lines += [f"# transport to {transport.peer}: {transport.throughput_bps / 1e6:.1f} Mbit/s, "
                  f"{transport.latency_s * 1e6:.0f} us per message (p95 {transport.latency_p95_s * 1e6:.0f} us)"]
    lines += ["# layer  measured_ms  c_j/e_i_ms  error"]
    lines += [f"# {l.net}:{l.index} {l.name} {l.seconds * 1e3:.4f} {compute_s(l.mults, mults_per_s) * 1e3:.4f} "
              f"{l.error(mults_per_s):+.1%}" for l in layers]
    return "\n".join(lines) + "\n"
