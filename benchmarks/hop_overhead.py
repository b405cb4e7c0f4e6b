"""Hop overhead: what the runtime adds per hop, against raw Zenoh and an in-process call.

Per activation size a real swarm sent (LeNet, AlexNet, VGG16), measured in one run:

- **in-process**: ``tensor_bytes`` + ``bytes_tensor`` (the serialisation a hop needs at least);
- **raw Zenoh**: a plain put of the payload to another process (written into a shared-memory
  pool of :mod:`devices.shm` first, as the runtime sends it), one-way (the receiving
  callback's ``time.time()`` minus the sender's before its put, one host, one clock) and the
  round trip with an 8-byte reply; peer sessions on loopback with shared memory on, as the
  runtime opens them. Twice: back to back (each put right after the last reply, both
  processes' caches warm), and *after an idle gap*: both processes left idle before each put for
  as long as the swarm's receivers had been idle before their hops (the median per size, at
  most :data:`MAX_IDLE_S`). A swarm's hop always meets a process that slept (and whose caches
  other processes' layers flushed): on this host a put after 5-50 ms idle took 0.2-0.4 ms more
  than back to back, for raw Zenoh as for the runtime, so the runtime's own cost is the runtime
  hop minus the raw put under the same conditions;
- **runtime hop**: 5-UAV ``--backend native`` swarms (no throttle, no pacing; random planner:
  many hops; one request per slot, so a hop never waits behind another request; the first third
  of the slots a warm-up), from the moment the sender's layer finished (the capture's radio
  start for the image) to the moment the receiver starts its layer on the tensor: serialising,
  the header, sealing, Zenoh, verification, reassembly, the hand-off to the compute thread,
  deserialising. The wire part (sender's radio start to the receiver's last byte) is beside it.

``--before REF`` also runs the runtime rung on the source tree of git revision REF (unpacked
with ``git archive`` into a temporary folder), in the same run, for a before/after ladder.

    python benchmarks/hop_overhead.py                                    # about 3 minutes here
    python benchmarks/hop_overhead.py --before b4c9eb2                   # and the ladder before the cut
    python benchmarks/hop_overhead.py --before b4c9eb2 --rounds 2        # two swarms a net and tree, in turn
    python benchmarks/hop_overhead.py --nets lenet:8 --repeats 5 --no-results   # a smoke run
    python benchmarks/hop_overhead.py --from a.json b.json               # the section from earlier --out files

Pipelining is measured by ``benchmarks/pipelining.py``. Not a test: the times depend on the host
and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: the source tree whose runtime is measured (``--before`` points the swarm runs at another one)
TREE = Path(os.environ.get("HOP_OVERHEAD_TREE") or HERE.parent)
sys.path.insert(0, str(TREE))
sys.path.insert(0, str(HERE))

#: the target the issue sets: at most this much added per hop at 1 MB
TARGET_S = 1e-3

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
    import struct

    import torch
    import zenoh

    from devices.launcher import worker_env
    from devices.shm import ShmPool
    from devices.zconf import free_tcp_port, peer_config

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    out = {}
    pool = ShmPool()  # the runtime's own send path for large payloads (a plain put below 64 kB)
    pool.reserve(max(4 * math.prod(shape) for shape in sizes.values()) if sizes else 0)
    with zenoh.open(peer_config([hub])) as s:
        ping = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pong = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(8))
        echo = subprocess.Popen([sys.executable, "-c", ECHO, hub], stdout=subprocess.PIPE, stdin=subprocess.PIPE,
                                text=True, env=worker_env(), cwd=TREE)
        try:
            echo.stdout.readline()
            deadline = time.monotonic() + 20
            while not ping.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            def put(payload: bytes):
                """(one-way, round trip) of one put, or None: no reply came."""
                t0, w0 = time.perf_counter(), time.time()
                ping.put(pool.payload(payload))
                while time.perf_counter() - t0 < REPLY_TIMEOUT_S:
                    reply = pong.try_recv()
                    if reply is not None:
                        return struct.unpack("d", reply.payload.to_bytes())[0] - w0, time.perf_counter() - t0
                    time.sleep(0.0001)
                return None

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
            echo.stdin.close()
            try:
                echo.wait(10)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()
    from devices.cleanup import remove_segments

    remove_segments(segments, only_unmapped=True, skip_self=True)  # no later session in this process needs ours
    return out


def hop_times(hops: list[dict]) -> list[tuple[int, float, float, float]]:
    """(bytes, hop, wire, idle) for every transfer of one request's record: hop = the receiver's
    layer start (``begun``, after deserialising) minus the sender's layer end (``end``; the radio
    start for the captured image); wire = the receiver's last byte minus the sender's radio
    start; idle = how long the receiver had done nothing for this request before the sender's
    radio start (since its last layer or send, else since the request began: one request per
    slot, so nothing else ran on it meanwhile); None for the image's hop, which starts the
    request (what its receiver did before, setting up the slot, is not recorded)."""
    out = []
    begin = hops[0]["start"] if hops else 0.0
    for i, h in enumerate(hops):
        if h["k"] != "tx" or "arrived" not in h or i + 1 >= len(hops) or hops[i + 1]["k"] != "cpu":
            continue
        ready = hops[i - 1]["end"] if i and hops[i - 1]["k"] == "cpu" else h["start"]
        busy = [p["end"] if p["k"] == "cpu" else p["left"] for p in hops[:i]
                if (p["k"] == "cpu" and p["uav"] == h["to"]) or (p["k"] == "tx" and p["from"] == h["to"])]
        idle = h["start"] - max([begin, *busy]) if i else None
        out.append((h["bytes_sent"], hops[i + 1]["begun"] - ready, h["arrived"] - h["start"], idle))
    return out


def warm_up_slots(requests: int) -> int:
    """Slots (one request each) whose hops are not counted: a third, at least one. Cold hops
    cost several ms: the first frame of a pair (the receiver maps the sender's shared-memory pool),
    and every first touch of a page of the receiver's mapping of it (about 0.45 ms per MB here)."""
    return max(1, requests // 3) if requests > 1 else 0


def runtime_hops(net: str, requests: int, seed: int) -> dict:
    """Per hop size, on a native swarm of 5 UAVs, random routes, one request per slot, the
    warm-up slots (:func:`warm_up_slots`) not counted."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": 5, "requests": requests,
                                                      "slots": requests, "seed": seed})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm=f"bench-hop-{net}", backend="native"))
    hop: dict[int, list[float]] = {}
    wire: dict[int, list[float]] = {}
    idle: dict[int, list[float]] = {}
    for r in result.records:
        if r.slot < warm_up_slots(requests):
            continue
        for size, full, w, gap in hop_times(r.hops):
            hop.setdefault(size, []).append(full)
            wire.setdefault(size, []).append(w)
            if gap is not None:
                idle.setdefault(size, []).append(gap)
    return {"net": net, "hops": {b: v for b, v in sorted(hop.items())}, "wires": wire, "idles": idle,
            "completed": result.summary["completed"], "matches_reference": result.summary["matches_reference"],
            "run_s": result.summary["run_s"]}


def pooled(runs: list[dict]) -> dict:
    """One net's swarms (the rounds) as one: every counted hop pooled, then medians per size."""
    def merge(key: str) -> dict[int, list[float]]:
        out: dict[int, list[float]] = {}
        for r in runs:
            for b, v in r[key].items():
                out.setdefault(int(b), []).extend(v)  # JSON made the byte counts strings
        return dict(sorted(out.items()))

    hop, wire, idle = merge("hops"), merge("wires"), merge("idles")
    return {"net": runs[0]["net"], "hop": {b: statistics.median(v) for b, v in hop.items()},
            "wire": {b: statistics.median(v) for b, v in wire.items()},
            "idle": {b: statistics.median(v) for b, v in idle.items()},
            "counts": {b: len(v) for b, v in hop.items()}, "swarms": len(runs),
            "completed": sum(r["completed"] for r in runs), "matches_reference": sum(r["matches_reference"] for r in runs),
            "run_s": sum(r["run_s"] for r in runs)}


def _in_fresh_process(argv: list[str], seed: int, tree: Path | None = None) -> dict:
    """Each swarm in a process of its own (a second swarm in one coordinator process timed out
    most AlexNet requests here); ``tree``: the source tree to import instead of this one."""
    env = {**os.environ, "HOP_OVERHEAD_TREE": str(tree)} if tree else None
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv, "--seed", str(seed)],
                         capture_output=True, text=True, cwd=tree or HERE.parent, env=env)
    if out.returncode:
        raise SystemExit(f"hop_overhead: {' '.join(argv)} failed: {out.stderr.strip()[-500:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _unpacked(ref: str, into: Path) -> Path:
    """The source tree of git revision ``ref``, unpacked under ``into`` (git archive: no worktree)."""
    tree = into / "tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(HERE.parent), "archive", "--format=tar", ref],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def ms(v: float | None, sign: str = "") -> str:
    return "-" if v is None else f"{v * 1e3:{sign}.3f} ms"


def baseline(row: dict) -> float | None:
    """The raw put the runtime hop is set against: after the swarm's idle gap (a file from before
    that rung: back to back)."""
    idle = row.get("zenoh_idle_s")
    return idle if idle is not None else row["zenoh_s"]


def markdown(ladder: list[dict], before: str | None, runs: list[dict]) -> str:
    from _results import table

    def added(t: float | None, base: float | None) -> str:
        return ms(None if t is None or base is None else t - base, "+")

    head = ["net", "bytes", "in-process", "raw Zenoh one-way, back to back", "receivers' idle gap",
            "raw Zenoh one-way after that gap", "raw Zenoh RTT", "runtime hop", "wire part",
            "**added by the runtime**", "added vs back to back"]
    head += [f"runtime hop before ({before})", "added before"] if before else []
    head += ["seal + verify", "HMAC-SHA256 instead", "hops"]
    body = []
    for r in ladder:
        zen, base = r["zenoh_s"], baseline(r)
        gap = "not recorded (the image's hop)" if r.get("idle_s") is None else ms(r["idle_s"])
        row = [r["net"], f"{r['bytes']:,}", ms(r["in_process_s"]), ms(zen) if zen else "no reply", gap,
               ms(r.get("zenoh_idle_s")), ms(r["zenoh_rtt_s"]), ms(r["runtime_s"]), ms(r["wire_s"]),
               f"**{added(r['runtime_s'], base)}**", added(r["runtime_s"], zen)]
        if before:
            row += [ms(r.get("before_s")), added(r.get("before_s"), base)]
        body.append(row + [ms(r["mac_s"]), ms(r["hmac_s"]), r["hops"]])
    text = ("Per hop, median, for the activation sizes real swarms sent. in-process: serialise + deserialise "
            "(`splitinfer.core.wire.tensor_bytes` / `bytes_tensor`); raw Zenoh: a plain put of the payload to another "
            "process on loopback (shared memory on, as the runtime opens sessions; from a `devices.shm` pool, as the "
            "runtime puts a payload of 64 kB or more, so both sides pay the same copy into shared memory), one-way = "
            "the receiving callback's `time.time()` minus the sender's before its put, back to back (each put right "
            "after the last reply) and after an idle gap (both processes idle before each put for as long as the "
            "swarm's receivers had been idle before their hops of that size, median, at most "
            f"{MAX_IDLE_S * 1e3:.0f} ms; the image's hop, whose receiver's idle time is not recorded, is set "
            "against back-to-back puts), and the round trip with an 8-byte reply; "
            "runtime hop: 5-UAV `--backend native` swarms (no throttle, no pacing; random planner: many hops; one "
            "request per slot, the first third of the slots a warm-up not counted: cold hops touch fresh pages of "
            "the sender's shared memory), from the sender's layer end (the radio start "
            "for the image) to the receiver's layer start on the deserialised tensor, one host, one clock; wire "
            "part: the sender's radio start to the receiver's last byte. \"added\" = runtime hop - raw Zenoh "
            "one-way after the same idle gap: a swarm's hop always meets processes that slept, and a raw put pays "
            "for that too, so back-to-back puts would count the host's wake-up as the runtime's (that difference is "
            "beside it). The raw put's gap is idle machine-wide, where a swarm's other UAVs compute during theirs and "
            "flush more of the caches: if anything the raw put is measured warmer than the runtime hop it is set "
            f"against, which counts against the runtime. Target: at most {TARGET_S * 1e3:.0f} ms at 1 MB. seal + verify: the MAC every frame "
            "carries (`splitinfer.core.auth`), timed in-process, beside HMAC-SHA256 over the same bytes. "
            + (f"\"before\": the same swarms run from the source tree of `{before}` in the same run. " if before else "")
            + "\n\n")
    text += table(head, body)
    text += "\nSwarms: " + "; ".join(f"{r['net']} {r['completed']} requests completed ({r.get('swarms', 1)} swarm"
                                     f"{'s' if r.get('swarms', 1) > 1 else ''}), {r['matches_reference']} equal to the "
                                     "unsplit model's logits" for r in runs) + ".\n"
    mb = [r for r in ladder if baseline(r) is not None and 0.5e6 <= r["bytes"] <= 2e6]
    at = at_one_mib(ladder)
    target = f"{TARGET_S * 1e3:.0f} ms"
    if at is not None:  # the target as the issue states it: a 1 MB activation
        text += (f"\nAt 1 MiB (no net sends exactly that; interpolated linearly in bytes between the sizes around "
                 f"it, {at[1]:,} and {at[2]:,} B) the runtime adds **{at[0] * 1e3:+.2f} ms** a hop: "
                 + (f"within the {target} target." if at[0] <= TARGET_S else f"over the {target} target.")
                 + "\n")
    if mb:  # every size near it, so that a miss just above 1 MB is seen
        worst = max(mb, key=lambda r: r["runtime_s"] - baseline(r))
        hot = max(r["runtime_s"] - r["zenoh_s"] for r in mb)
        rows = ", ".join(f"{r['net']} {r['bytes']:,} B {added(r['runtime_s'], baseline(r))}" for r in mb)
        within = sum(r["runtime_s"] - baseline(r) <= TARGET_S for r in mb)
        text += (f"\nEvery size from 0.5 to 2 MB ({rows}): {within} of {len(mb)} within {target}; the most added "
                 f"**{(worst['runtime_s'] - baseline(worst)) * 1e3:.2f} ms** ({worst['net']} {worst['bytes']:,} B; "
                 f"up to {hot * 1e3:.2f} ms against back-to-back puts).\n")
    return text


def at_one_mib(ladder: list[dict]):
    """(added at 1 MiB interpolated between the nearest sizes below and above, those sizes), or None."""
    mib = 1 << 20
    rows = sorted((r["bytes"], r["runtime_s"] - baseline(r)) for r in ladder if baseline(r) is not None)
    below = [r for r in rows if r[0] <= mib]
    above = [r for r in rows if r[0] > mib]
    if not below or not above:
        return None
    (b0, a0), (b1, a1) = below[-1], above[0]
    return a0 + (a1 - a0) * (mib - b0) / (b1 - b0), b0, b1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--nets", default="lenet:60,alexnet:18,vgg16:10", help="net:requests pairs for the native swarms")
    ap.add_argument("--rounds", type=int, default=1,
                    help="swarms per net and tree, run in turn (round k: this tree's, then --before's, seed + k); "
                         "their hops are pooled")
    ap.add_argument("--before", metavar="REF", help="also run the swarms from git revision REF's source tree")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--from", dest="from_files", type=Path, nargs="+",
                    help="render the section from earlier --out files (their ladders one after another)")
    ap.add_argument("--no-results", action="store_true")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: one native swarm's hops, as JSON on stdout
    args = ap.parse_args()
    if args.one:
        net, k = args.one.split(":")
        print(json.dumps(runtime_hops(net, int(k), args.seed)))
        return 0
    from _results import Measurement, stamp, update_section

    if args.from_files:  # earlier runs' figures, each stamped with the load its own run recorded
        done = [json.loads(f.read_text()) for f in args.from_files]
        unrecorded = [str(f) for f, d in zip(args.from_files, done) if not isinstance(d.get("measured"), dict)]
        if unrecorded:
            raise SystemExit(f"hop_overhead: {', '.join(unrecorded)} holds no record of its measuring run "
                             "(when, at what load); measure again with --out")
        befores = {d.get("before_ref") for d in done if d.get("before")}
        text = markdown([row for d in done for row in d["ladder"]], befores.pop() if len(befores) == 1 else None,
                        [r for d in done for r in d["runs"]])
        measured = [d["measured"] for d in done]
        if args.no_results:
            print(stamp(measured=measured) + "\n" + text)
        else:
            update_section("hop_overhead", text, measured=measured)
        return 0
    measuring = Measurement()
    from splitinfer.core.costs import net_profile

    pairs = [(n, int(k)) for n, k in (p.split(":") for p in args.nets.split(","))] if args.nets else []
    sizes = {f"{n}:{b}": (1, b // 4) for n, _ in pairs
             for b in {net_profile(n).input_bytes, *(layer.out_bytes for layer in net_profile(n).layers)}}
    # the swarms first (each in a process of its own), for the idle gaps their receivers saw; this
    # tree's and the --before tree's in turn, round by round, so a drift of the host hits both
    now: dict[str, list[dict]] = {n: [] for n, _ in pairs}
    then: dict[str, list[dict]] = {n: [] for n, _ in pairs}
    tmp = Path(tempfile.mkdtemp(prefix="hop-before-"))
    try:
        tree = _unpacked(args.before, tmp) if args.before else None
        for k in range(args.rounds):
            for n, requests in pairs:
                now[n].append(_in_fresh_process(["--one", f"{n}:{requests}"], args.seed + k))
                if tree is not None:
                    then[n].append(_in_fresh_process(["--one", f"{n}:{requests}"], args.seed + k, tree))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    runs = [pooled(now[n]) for n, _ in pairs]
    before = {n: pooled(then[n]) for n, _ in pairs if then[n]}
    idle = {f"{r['net']}:{b}": min(MAX_IDLE_S, gap) for r in runs for b, gap in r["idle"].items()}
    zen = raw_zenoh(sizes, args.repeats, idle) if sizes else {}
    for tag, r in [*(("now", r) for r in runs), *(("before", r) for r in before.values())]:
        print(f"{r['net']} ({tag}): {r['completed']} completed, {r['matches_reference']} equal to the unsplit model, "
              f"{sum(r['counts'].values())} hops counted", flush=True)
        print(json.dumps(r), file=sys.stderr, flush=True)
    ladder = []
    for r in runs:
        for b, t in r["hop"].items():
            key = f"{r['net']}:{b}"
            seal, sha = mac_s(b, min(args.repeats, 10) if b > 4e6 else args.repeats)
            ladder.append({"net": r["net"], "bytes": b, "runtime_s": t, "wire_s": r["wire"][b],
                           "zenoh_s": zen[key][0], "zenoh_rtt_s": zen[key][1], "zenoh_idle_s": zen[key][2],
                           "idle_s": idle.get(key), "hops": r["counts"][b],
                           "mac_s": seal, "hmac_s": sha, "in_process_s": in_process(sizes[key], args.repeats),
                           "before_s": before.get(r["net"], {}).get("hop", {}).get(b)})
    for row in ladder:
        base = baseline(row)
        added = "-" if base is None else ms(row["runtime_s"] - base, "+")
        was = f", before {ms(row['before_s'])}" if args.before else ""
        print(f"{row['net']:7s} {row['bytes']:>10,} B: in-process {ms(row['in_process_s'])}, raw Zenoh one-way "
              f"{ms(row['zenoh_s'])} back to back, {ms(row.get('zenoh_idle_s'))} after {ms(row.get('idle_s'))} idle "
              f"(RTT {ms(row['zenoh_rtt_s'])}), runtime hop {ms(row['runtime_s'])}{was} "
              f"(wire {ms(row['wire_s'])}), added {added} (seal + verify {ms(row['mac_s'])}, HMAC-SHA256 "
              f"{ms(row['hmac_s'])}; {row['hops']} hops)", flush=True)
    measured = measuring.stop()
    if args.out:
        args.out.write_text(json.dumps({"runs": runs, "before": before, "before_ref": args.before, "ladder": ladder,
                                        "measured": measured}, indent=1))
    if not args.no_results:
        update_section("hop_overhead", markdown(ladder, args.before, runs), measured=[measured])
    return 0


if __name__ == "__main__":
    sys.exit(main())
