"""Hop overhead and pipelining benchmark: what the runtime adds per hop, and what overlap buys.

Per activation size a real swarm sent, measured in one run:

- **in-process**: ``tensor_bytes`` + ``bytes_tensor`` (the serialisation a hop needs at least);
- **raw Zenoh**: a put of the payload to another process and a 1-byte reply (round trip), plain
  peer sessions on loopback (shared memory on, as the runtime opens them);
- **runtime hop**: 5-UAV ``--backend native`` swarms (no throttle, no pacing; random planner: many
  hops) of LeNet and AlexNet; per hop the receiver's "last byte here" minus the sender's radio
  start: chunking, sealing, Zenoh, verification and reassembly (both ``time.time()``, one host).

Pipelining: offline AlexNet (every request at once) over 5 native workers, requests per second
against the unsplit model in one process with one thread, in the same run.

    python benchmarks/hop_overhead.py
    python benchmarks/hop_overhead.py --nets lenet:40,alexnet:6,vgg16:2 --pipeline-requests 40

Not a test: the times depend on the host and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))


ECHO = r"""
import sys, zenoh
from devices.zconf import peer_config
with zenoh.open(peer_config([], [sys.argv[1]])) as s:
    pong = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = s.declare_subscriber("bench/ping", zenoh.handlers.FifoChannel(8))
    print("ready", flush=True)
    while True:
        sample = sub.recv()
        if sample.payload.to_bytes()[:4] == b"stop":
            break
        pong.put(b"x")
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


def raw_zenoh(sizes: dict, repeats: int) -> dict:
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
                times = []
                for k in range(repeats + 3):
                    t0 = time.perf_counter()
                    ping.put(payload)
                    pong.recv()
                    if k >= 3:  # warm-up
                        times.append(time.perf_counter() - t0)
                out[name] = statistics.median(times)
            ping.put(b"stop")
        finally:
            try:
                echo.wait(10)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()
    return out


def runtime_hops(net: str, requests: int, seed: int) -> dict:
    """Per hop size: arrived - start on a native swarm (no throttle, no pacing), 5 UAVs, random routes."""
    from splitinfer.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": 5, "requests": requests, "slots": 1,
                                                      "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm=f"bench-hop-{net}", backend="native"))
    by_size: dict[int, list[float]] = {}
    for r in result.records:
        for h in r.hops:
            if h["k"] == "tx" and "arrived" in h:
                by_size.setdefault(h["bytes_sent"], []).append(h["arrived"] - h["start"])
    return {"net": net, "by_size": {b: statistics.median(v) for b, v in sorted(by_size.items())},
            "hops": sum(len(v) for v in by_size.values()), "completed": result.summary["completed"],
            "matches_reference": result.summary["matches_reference"], "run_s": result.summary["run_s"]}


def pipelining(requests: int, seed: int) -> dict:
    """Offline AlexNet: every request at once over 5 native workers vs the unsplit model, one thread."""
    import torch

    from splitinfer.config import resolve_scenario
    from splitinfer.images import image_set
    from splitinfer.nets import build_split_net
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "alexnet", "uavs": 5, "requests": requests, "slots": 1,
                                                      "slot_s": 1e-3, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner="static", swarm="bench-pipe", backend="native"))
    done = [r for r in result.records if r.status == "completed"]
    swarm_tput = len(done) / result.summary["run_s"]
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
            single = requests / (time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return {"requests": requests, "completed": len(done), "swarm_per_s": swarm_tput, "unsplit_per_s": single,
            "ratio": swarm_tput / single, "hops_per_request": statistics.median(len(r.bytes_sent) for r in done)}


def markdown(ladder: list[dict], pipe: dict | None, load: str) -> str:
    from _results import table

    body = [[r["net"], f"{r['bytes']:,}", f"{r['in_process_s'] * 1e3:.3f} ms", f"{r['zenoh_s'] * 1e3:.3f} ms",
             f"{r['runtime_s'] * 1e3:.3f} ms", f"{(r['runtime_s'] - r['zenoh_s']) * 1e3:+.3f} ms"] for r in ladder]
    text = ("Per hop, median, for the activation sizes real swarms sent. in-process: serialise + deserialise; "
            "raw Zenoh: put of the payload + 1-byte reply between two processes on loopback (round trip); "
            "runtime hop: a 5-UAV `--backend native` swarm (no throttle, no pacing; random planner), the "
            "receiver's last byte minus the sender's radio start: chunking, sealing, Zenoh, verification, "
            "reassembly. \"added\" = runtime hop - raw Zenoh round trip. "
            f"Shared 2-core machine ({load}): absolute times are inflated by other jobs.\n\n")
    text += table(["net", "bytes", "in-process", "raw Zenoh RTT", "runtime hop", "added by the runtime"], body)
    if pipe:
        text += (f"\nPipelining, offline AlexNet ({pipe['requests']} requests at once, static planner, median "
                 f"{pipe['hops_per_request']:.0f} hops a request) over 5 native workers: "
                 f"{pipe['swarm_per_s']:.2f} requests/s vs the unsplit model in one process with one thread "
                 f"{pipe['unsplit_per_s']:.2f}/s, ratio **{pipe['ratio']:.2f}x** (target 1.5x, 2.0x the limit on "
                 f"2 cores; {pipe['completed']}/{pipe['requests']} completed).\n")
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--nets", default="lenet:40,alexnet:6", help="net:requests pairs for the native swarms")
    ap.add_argument("--pipeline-requests", type=int, default=20, help="0: skip the pipelining run")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--no-results", action="store_true")
    args = ap.parse_args()
    from _results import load_average, update_section

    runs = [runtime_hops(n, int(k), args.seed) for n, k in (p.split(":") for p in args.nets.split(","))]
    for r in runs:
        print(json.dumps(r), flush=True)
    sizes = {f"{r['net']}:{b}": (1, b // 4) for r in runs for b in r["by_size"]}
    zen = raw_zenoh(sizes, args.repeats)
    ladder = []
    for r in runs:
        for b, t in r["by_size"].items():
            key = f"{r['net']}:{b}"
            ladder.append({"net": r["net"], "bytes": b, "runtime_s": t, "zenoh_s": zen[key],
                           "in_process_s": in_process(sizes[key], args.repeats)})
    pipe = pipelining(args.pipeline_requests, args.seed) if args.pipeline_requests else None
    print(json.dumps(pipe), flush=True)
    if args.out:
        args.out.write_text(json.dumps({"runs": runs, "ladder": ladder, "pipelining": pipe}, indent=1))
    if not args.no_results:
        update_section("hop_overhead", markdown(ladder, pipe, load_average()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
