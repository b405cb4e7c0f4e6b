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

The rungs live apart: :mod:`benchmarks.hop_swarm` (the runtime's, one swarm a process),
:mod:`benchmarks.hop_raw` (in-process, seal, raw Zenoh) and :mod:`benchmarks.hop_report` (the
section); this module runs them in turn and writes the section.

    python -m benchmarks.hop_overhead                                  # about 3 minutes here
    python -m benchmarks.hop_overhead --before REF                     # and git revision REF's ladder beside it
    python -m benchmarks.hop_overhead --before REF --rounds 2          # two swarms a net and tree, in turn
    python -m benchmarks.hop_overhead --nets lenet:8 --repeats 5 --no-results   # a smoke run
    python -m benchmarks.hop_overhead --from a.json b.json             # the section from earlier --out files

Pipelining is measured by :mod:`benchmarks.pipelining`. Not a test: the times depend on the host
and on what else runs on it.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

from benchmarks.hop_raw import MAX_IDLE_S, in_process, mac_s, raw_zenoh
from benchmarks.hop_report import baseline, markdown, ms
from benchmarks.hop_swarm import in_fresh_process, pooled, unpacked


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
    args = ap.parse_args()
    from benchmarks._results import Measurement, stamp, update_section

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
        tree = unpacked(args.before, tmp) if args.before else None
        for k in range(args.rounds):
            for n, requests in pairs:
                now[n].append(in_fresh_process(n, requests, args.seed + k))
                if tree is not None:
                    then[n].append(in_fresh_process(n, requests, args.seed + k, tree))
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
