"""Radio benchmark: the same seeded workload on three levels of network emulation.

1. ``loopback, app pacing``: every worker a process of this host, Zenoh on loopback (large
   payloads through shared memory), each sender releasing its chunks at rho_ik;
2. ``netns, app pacing``: one network namespace per UAV, Zenoh over TCP across a bridge with
   shared memory off, the same pacing in the worker;
3. ``netns, kernel shaping``: the same namespaces, the worker does not pace; htb classes hold
   every UAV-to-UAV link to rho_ik (``--radio tc``);
4. ``netns, kernel shaping, 2 % loss`` (``--loss``; skip with ``--loss 0``): the kernel also
   drops packets between UAVs at random, which the cost model does not predict.

Per level: measured/predicted per request (the cost model's FIFO prediction) and per radio hop
(first byte handed to the radio -> last byte at the receiver, against 8K/rho), the bytes the
kernel links carried against the payload, and the drift of measured from predicted latency.
Needs root for levels 2-4 (they are skipped, with the reason, without it).

    python -m benchmarks.radio                          # LeNet and AlexNet, writes RESULTS.md
    python -m benchmarks.radio --nets lenet --out radio.json --no-results

Not a test: timings depend on the host (2 cores here, shared with other jobs).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


#: Seeded workloads: 3 UAVs, the random planner (many hops: the radio is what is measured).
WORKLOADS = {"lenet": {"requests": 30, "slots": 3, "slot_s": 0.02}, "alexnet": {"requests": 3, "slots": 1}}
LEVELS = [("loopback, app pacing", {}), ("netns, app pacing", {"hosts": "netns"}),
          ("netns, kernel shaping", {"hosts": "netns", "radio": "tc"})]


def _ladder(values: list[float]) -> str:
    from splitinfer.runtime.records import percentile

    if not values:
        return "-"
    return " / ".join(f"{percentile(values, q):.2f}" for q in (50, 90))


def run_level(net: str, uavs: int, seed: int, planner: str, hosts: dict) -> dict:
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.hosts import HostsConfig

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": uavs, "seed": seed, **WORKLOADS[net]})
    t0 = time.monotonic()
    # no time dilation: the levels differ only in what carries the bytes
    result = run_launch(LaunchConfig(scenario, planner=planner, join_timeout_s=300.0, hosts=HostsConfig(**hosts),
                                     time_dilation=1.0))
    done = [r for r in result.records if r.status == "completed"]
    hops = [h for r in done for h in r.hops if h.get("k") == "tx" and h.get("end", 0) > h.get("start", 0)]
    s, net_report = result.summary, result.summary.get("hosts", {})
    return {
        "net": net, "hosts": hosts, "completed": s["completed"], "failed": s["failed"], "lost": s["lost"],
        "requests": s["requests"], "request_ratios": [r.measured_s / r.predicted_s for r in done],
        "hop_ratios": [(h["arrived"] - h["start"]) / (h["end"] - h["start"]) for h in hops if "arrived" in h],
        "hops": len(hops), "drift_p50_s": s["drift_p50_s"], "drift_p95_s": s["drift_p95_s"],
        "payload_bytes": s["shared_bytes_sent"], "link_bytes": net_report.get("link_bytes"),
        "dropped_packets": net_report.get("dropped_packets"), "paced_s": s["paced_s"],
        "matches_reference": s["matches_reference"], "wall_s": time.monotonic() - t0,
    }


def row(label: str, r: dict) -> list:
    wire = (f"{r['link_bytes'] / r['payload_bytes']:.3f}" if r.get("link_bytes") and r["payload_bytes"] else "-")
    ms = lambda v: "-" if v is None else f"{v * 1e3:+.1f}"  # noqa: E731
    return [r["net"], label, f"{r['completed']}/{r['failed'] - r['lost']}/{r['lost']}", _ladder(r["request_ratios"]),
            _ladder(r["hop_ratios"]), r["hops"], f"{ms(r['drift_p50_s'])} / {ms(r['drift_p95_s'])}", wire,
            "-" if r.get("dropped_packets") is None else r["dropped_packets"], f"{r['paced_s']:.2f}",
            f"{r['matches_reference']}/{r['completed']}"]


HEADER = ["net", "emulation", "completed / failed / lost", "request measured/predicted p50 / p90",
          "hop measured/predicted p50 / p90", "radio hops", "drift p50 / p95 (ms)", "link bytes / payload",
          "packets dropped", "worker pacing waits (s)", "logits exact"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nets", default="lenet,alexnet")
    p.add_argument("--uavs", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--planner", default="random")
    p.add_argument("--loss", type=float, default=0.02, help="loss of the fourth level (0: no fourth level)")
    p.add_argument("--out", help="write the raw rows as JSON")
    p.add_argument("--no-results", action="store_true", help="do not rewrite benchmarks/RESULTS.md")
    args = p.parse_args(argv)
    from benchmarks._results import table, update_section

    levels = list(LEVELS)
    if args.loss:
        levels.append((f"netns, kernel shaping, {args.loss:.0%} loss", {"hosts": "netns", "radio": "tc",
                                                                       "loss": args.loss}))
    rows, raw, skipped = [], [], []
    for net in args.nets.split(","):
        for label, hosts in levels:
            if hosts.get("hosts") == "netns" and os.geteuid() != 0:
                skipped.append(f"{net}, {label}: needs root")
                continue
            print(f"radio.py: {net}, {label} ...", file=sys.stderr, flush=True)
            r = run_level(net, args.uavs, args.seed, args.planner, hosts)
            raw.append({"level": label, **r})
            rows.append(row(label, r))
            print("  " + " | ".join(str(c) for c in rows[-1]), file=sys.stderr, flush=True)
    text = table(HEADER, rows)
    notes = (f"\n{args.uavs} UAVs, planner {args.planner} (many hops: the radio is what is measured), seed "
             f"{args.seed}, workloads {json.dumps({n: WORKLOADS[n] for n in args.nets.split(',')})}, default "
             "preset (20 MHz: 20-100 Mbit/s links). A hop is measured from the first byte handed to the radio "
             "to the last byte at the receiver, against 8K/rho; link bytes are what the senders' htb classes "
             "counted (IP/TCP/Zenoh headers and acks included), so they exist only across namespaces.\n")
    if skipped:
        notes += "\nSkipped: " + "; ".join(skipped) + "\n"
    print(text + notes)
    if args.out:
        Path(args.out).write_text(json.dumps(raw, indent=1))
    if not args.no_results:
        update_section("radio", text + notes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
