"""Hop overhead and pipelining benchmark: what the runtime adds per hop, and what overlap buys.

Per activation size a real swarm sent (LeNet, AlexNet, VGG16), measured in one run:

- **in-process**: ``tensor_bytes`` + ``bytes_tensor`` (the serialisation a hop needs at least);
- **raw Zenoh**: a plain put of the payload to another process, one-way (receiver's
  ``time.time()`` minus the sender's) and round trip (an 8-byte reply), peer sessions on
  loopback with shared memory on, as the runtime opens them;
- **runtime hop**: 5-UAV ``--backend native`` swarms (no throttle, no pacing; random planner: many
  hops; one request per slot, so hops do not queue behind other requests; the first slot a
  warm-up); per hop the receiver's "last byte here" minus the sender's radio start: chunking,
  sealing, Zenoh, verification and reassembly (both ``time.time()``, one host).

Pipelining: offline AlexNet (every request at once) over 5 native workers, requests per second
from the first capture to the last decision, against the unsplit model in one process with one
thread, in the same run.

    python benchmarks/hop_overhead.py                                  # about 4 minutes here
    python benchmarks/hop_overhead.py --nets lenet:10 --repeats 5 --pipeline-requests 4 --no-results   # a smoke run

Not a test: the times depend on the host and on what else runs on it.

Why one script of over 300 lines: the three rungs of the ladder and the pipelining run must be
measured in one process order (raw Zenoh first) to be comparable; a benchmark is read whole.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))


ECHO = r"""
import struct, sys, time, zenoh
from devices.zconf import peer_config
with zenoh.open(peer_config([], [sys.argv[1]])) as s:
    pong = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = s.declare_subscriber("bench/ping", zenoh.handlers.FifoChannel(8))
    t0 = time.monotonic()
    while not pong.matching_status.matching and time.monotonic() - t0 < 20:
        time.sleep(0.01)  # a reply put before the bench's subscriber is known would be lost
    print("ready", flush=True)
    while True:
        sample = sub.recv()
        got = time.time()  # when the last byte is here: the runtime hop's "arrived" is taken the same way
        if sample.payload.to_bytes()[:4] == b"stop":
            break
        pong.put(struct.pack("d", got))
"""


def in_process(shape, repeats: int) -> float:
    import torch

    from splitinfer.wire import bytes_tensor, tensor_bytes

    x = torch.randn(shape)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        dtype, shp, data = tensor_bytes(x)
        bytes_tensor(dtype, shp, data)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def mac_s(nbytes: int, repeats: int) -> float:
    """Median of one frame's seal (sender) plus its verification (receiver): the HMAC-SHA256
    over header and payload every hop carries (:mod:`splitinfer.auth`), in-process."""
    from splitinfer.auth import Signer, Verifier

    secret = b"s" * 32
    signer, verifier = Signer(secret, 1, "bench"), Verifier(secret, run="bench")
    payload, body = os.urandom(nbytes), b"h" * 200
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        verifier.open(signer.seal(body, payload), payload)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


#: a raw put whose reply has not come after this long is left out
REPLY_TIMEOUT_S = 2.0


def raw_zenoh(sizes: dict, repeats: int) -> dict:
    """Per size: (one-way, round trip) medians of a plain put to another process on loopback.

    One-way is the receiver's ``time.time()`` at the sample minus the sender's before its put
    (one host, one clock), as the runtime hop below is measured; the round trip adds the echo's
    8-byte reply."""
    import struct

    import torch
    import zenoh

    from devices.launcher import worker_env
    from devices.zconf import free_tcp_port, peer_config

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    out = {}
    with zenoh.open(peer_config([hub])) as s:
        ping = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pong = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(8))
        echo = subprocess.Popen([sys.executable, "-c", ECHO, hub], stdout=subprocess.PIPE, text=True,
                                env=worker_env(), cwd=HERE.parent)
        try:
            echo.stdout.readline()
            deadline = time.monotonic() + 20
            while not ping.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            for name, shape in sizes.items():
                payload = torch.randn(shape).numpy().tobytes()
                one_way, rtt = [], []
                for k in range(repeats + 3):
                    t0, w0 = time.perf_counter(), time.time()
                    ping.put(payload)
                    reply = None
                    while reply is None and time.perf_counter() - t0 < REPLY_TIMEOUT_S:
                        reply = pong.try_recv()
                        if reply is None:
                            time.sleep(0.0001)
                    if reply is None:  # a reply that never came: this size is shown as "no reply"
                        rtt = []
                        break
                    got = struct.unpack("d", reply.payload.to_bytes())[0]
                    if k >= 3:  # warm-up
                        rtt.append(time.perf_counter() - t0)
                        one_way.append(got - w0)
                out[name] = (statistics.median(one_way), statistics.median(rtt)) if rtt else (None, None)
            ping.put(b"stop")
        finally:
            try:
                echo.wait(10)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()
    return out


def runtime_hops(net: str, requests: int, seed: int) -> dict:
    """Per hop size: arrived - start on a native swarm (no throttle, no pacing), 5 UAVs, random
    routes, one request per slot (so no hop waits behind another request's compute); the first
    slot's hops are a warm-up and not counted (a pair's first frame took 5-10 ms: Zenoh maps the
    peer's shared memory)."""
    from splitinfer.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": 5, "requests": requests,
                                                      "slots": requests, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm=f"bench-hop-{net}", backend="native"))
    by_size: dict[int, list[float]] = {}
    for r in result.records:
        if r.slot == 0 and requests > 1:
            continue
        for h in r.hops:
            if h["k"] == "tx" and "arrived" in h:
                by_size.setdefault(h["bytes_sent"], []).append(h["arrived"] - h["start"])
    return {"net": net, "by_size": {b: statistics.median(v) for b, v in sorted(by_size.items())},
            "counts": {b: len(v) for b, v in sorted(by_size.items())},
            "hops": sum(len(v) for v in by_size.values()), "completed": result.summary["completed"],
            "matches_reference": result.summary["matches_reference"], "run_s": result.summary["run_s"]}


def pipelining(requests: int, seed: int, planner: str) -> dict:
    """Offline AlexNet: every request at once over 5 native workers vs the unsplit model, one thread.

    The swarm's throughput is completed requests over the span from the first capture sent to
    the last decision (so the slot's set-up, loading every layer's weights, is not counted)."""
    import torch

    from splitinfer.config import resolve_scenario
    from splitinfer.images import image_set
    from splitinfer.nets import build_split_net
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "alexnet", "uavs": 5, "requests": requests, "slots": 1,
                                                      "slot_s": 1e-3, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner=planner, swarm="bench-pipe", backend="native"))
    done = [r for r in result.records if r.status == "completed"]
    first = min(r.issued_s for r in done)
    span = max(r.issued_s + r.e2e_s for r in done) - first
    swarm_tput = len(done) / span
    cpu_s = sum(h["end"] - h["start"] for r in done for h in r.hops if h["k"] == "cpu")
    images = image_set("alexnet", seed, None).images
    net = build_split_net("alexnet", seed, None)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.inference_mode():
            net.reference(images[0])
            t0 = time.perf_counter()
            for k in range(requests):
                net.reference(images[k % len(images)])
            single_s = (time.perf_counter() - t0) / requests
    finally:
        torch.set_num_threads(threads)
    cores = os.cpu_count() or 1
    stages = {}
    for r in done:
        for h in r.hops:
            if h["k"] == "cpu":
                stages.setdefault(h["uav"], []).append(h["end"] - h["start"])
    busiest = max(sum(v) for v in stages.values()) / span if stages else None
    return {"requests": requests, "completed": len(done), "planner": planner, "span_s": span,
            "swarm_per_s": swarm_tput, "unsplit_per_s": 1 / single_s, "ratio": swarm_tput * single_s,
            "cores": cores, "compute_share": cpu_s / (cores * span), "busiest_uav_share": busiest,
            "layer_s_per_request": cpu_s / len(done), "unsplit_s_per_request": single_s,
            "uavs_used": len(stages),
            "hops_per_request": statistics.median(len(r.bytes_sent) for r in done)}


def markdown(ladder: list[dict], pipe: dict | None, load: str) -> str:
    from _results import table

    def ms(v, sign=""):
        return "no reply" if v is None else f"{v * 1e3:{sign}.3f} ms"

    body = [[r["net"], f"{r['bytes']:,}", ms(r["in_process_s"]), ms(r["zenoh_s"]), ms(r["zenoh_rtt_s"]),
             ms(r["runtime_s"]), "-" if r["zenoh_s"] is None else f"**{ms(r['runtime_s'] - r['zenoh_s'], '+')}**",
             ms(r["mac_s"]), r["hops"]] for r in ladder]
    text = ("Per hop, median, for the activation sizes real swarms sent. in-process: serialise + deserialise "
            "(`splitinfer.wire.tensor_bytes` / `bytes_tensor`), what a hop costs with no transport at all; "
            "raw Zenoh: a plain put of the payload to another process on loopback (shared memory on, as the "
            "runtime opens sessions), one-way = the receiver's `time.time()` at the sample minus the sender's "
            "before its put, and the round trip with an 8-byte reply; runtime hop: 5-UAV `--backend native` "
            "swarms (no throttle, no pacing; random planner: many hops; one request per slot, the first slot a "
            "warm-up not counted), the receiver's "
            "last byte minus the sender's radio start, measured the same way: chunking, sealing, Zenoh, verification, reassembly. "
            "\"added\" = runtime hop - raw Zenoh one-way (target: at most 1 ms at 1 MB); \"seal + verify\": the "
            "HMAC-SHA256 over header and payload that every frame carries (`splitinfer.auth`), timed in-process. "
            f"Shared 2-core machine ({load}): absolute times are inflated by other jobs.\n\n")
    text += table(["net", "bytes", "in-process", "raw Zenoh one-way", "raw Zenoh RTT", "runtime hop",
                   "added by the runtime", "of which seal + verify", "hops"], body)
    if pipe:
        busiest = "-" if pipe["busiest_uav_share"] is None else f"{pipe['busiest_uav_share']:.0%}"
        text += (f"\nPipelining, offline AlexNet ({pipe['requests']} requests at once, {pipe['planner']} planner, "
                 f"median {pipe['hops_per_request']:.0f} hops a request, {pipe['uavs_used']} UAVs computing) over "
                 f"5 native workers: **{pipe['swarm_per_s']:.2f} requests/s** (first capture to last decision, "
                 f"{pipe['span_s']:.1f} s) vs the unsplit model in one process with one thread "
                 f"{pipe['unsplit_per_s']:.2f}/s: ratio **{pipe['ratio']:.2f}x** (target 1.5x; {pipe['cores']} "
                 f"cores make {pipe['cores']:.1f}x the limit; {pipe['completed']}/{pipe['requests']} completed). "
                 f"On average {pipe['compute_share'] * pipe['cores']:.2f} layers were computing at once; a request's "
                 f"layers took {pipe['layer_s_per_request'] * 1e3:.0f} ms of wall time in the swarm (time-sliced "
                 f"with the others) vs {pipe['unsplit_s_per_request'] * 1e3:.0f} ms unsplit; the busiest UAV "
                 f"computed {busiest} of the span.\n")
    return text


def _in_fresh_process(argv: list[str], seed: int) -> dict:
    """Each swarm in a process of its own: a second swarm in one coordinator process timed out
    most AlexNet requests here (LeNet then AlexNet, spawn and fork alike; not solved)."""
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv, "--seed", str(seed)],
                         capture_output=True, text=True, cwd=HERE.parent)
    if out.returncode:
        raise SystemExit(f"hop_overhead: {' '.join(argv)} failed: {out.stderr.strip()[-500:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("by_size", "counts"):  # JSON made the byte counts strings
        if key in row:
            row[key] = {int(b): v for b, v in row[key].items()}
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--nets", default="lenet:30,alexnet:12", help="net:requests pairs for the native swarms")
    ap.add_argument("--pipeline-requests", type=int, default=30, help="0: skip the pipelining run")
    ap.add_argument("--pipeline-planner", default="static")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--no-results", action="store_true")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: one native swarm's hops, as JSON on stdout
    ap.add_argument("--pipe-only", type=int, help=argparse.SUPPRESS)  # internal: the pipelining run, as JSON
    args = ap.parse_args()
    if args.one:
        net, k = args.one.split(":")
        print(json.dumps(runtime_hops(net, int(k), args.seed)))
        return 0
    if args.pipe_only:
        print(json.dumps(pipelining(args.pipe_only, args.seed, args.pipeline_planner)))
        return 0
    from _results import load_average, update_section

    from splitinfer.costs import net_profile

    pairs = [(n, int(k)) for n, k in (p.split(":") for p in args.nets.split(","))] if args.nets else []
    # raw Zenoh first, in a process no swarm has run in yet (after one, the echo's replies stopped
    # after the first size), for every activation size the nets can send
    sizes = {f"{n}:{b}": (1, b // 4) for n, _ in pairs
             for b in {net_profile(n).input_bytes, *(layer.out_bytes for layer in net_profile(n).layers)}}
    zen = raw_zenoh(sizes, args.repeats) if sizes else {}
    runs = [_in_fresh_process(["--one", f"{n}:{k}"], args.seed) for n, k in pairs]
    for r in runs:
        print(json.dumps(r), file=sys.stderr, flush=True)
    ladder = []
    for r in runs:
        for b, t in r["by_size"].items():
            key = f"{r['net']}:{b}"
            ladder.append({"net": r["net"], "bytes": b, "runtime_s": t, "zenoh_s": zen[key][0],
                           "zenoh_rtt_s": zen[key][1], "hops": r["counts"][b], "mac_s": mac_s(b, args.repeats),
                           "in_process_s": in_process(sizes[key], args.repeats)})
    for row in ladder:
        raw = "not delivered" if row["zenoh_s"] is None else \
            f"{row['zenoh_s'] * 1e3:.3f} ms (RTT {row['zenoh_rtt_s'] * 1e3:.3f})"
        added = "-" if row["zenoh_s"] is None else f"{(row['runtime_s'] - row['zenoh_s']) * 1e3:+.3f} ms"
        print(f"{row['net']:7s} {row['bytes']:>10,} B: in-process {row['in_process_s'] * 1e3:.3f} ms, raw Zenoh "
              f"one-way {raw}, runtime hop {row['runtime_s'] * 1e3:.3f} ms, added {added} "
              f"(seal + verify {row['mac_s'] * 1e3:.3f} ms; {row['hops']} hops)", flush=True)
    pipe = _in_fresh_process(["--pipe-only", str(args.pipeline_requests), "--pipeline-planner",
                              args.pipeline_planner], args.seed) if args.pipeline_requests else None
    if pipe:
        print(json.dumps(pipe), flush=True)
        print(f"pipelining: swarm {pipe['swarm_per_s']:.2f}/s vs unsplit {pipe['unsplit_per_s']:.2f}/s: "
              f"{pipe['ratio']:.2f}x", flush=True)
    if args.out:
        args.out.write_text(json.dumps({"runs": runs, "ladder": ladder, "pipelining": pipe}, indent=1))
    if not args.no_results:
        update_section("hop_overhead", markdown(ladder, pipe, load_average()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
