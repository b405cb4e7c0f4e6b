"""The hop ladder's section of RESULTS.md (:mod:`benchmarks.hop_overhead`), from its rows."""
from __future__ import annotations

from benchmarks.hop_raw import MAX_IDLE_S

#: the target: at most this much added by the runtime per hop at 1 MB
TARGET_S = 1e-3


def ms(v: float | None, sign: str = "") -> str:
    return "-" if v is None else f"{v * 1e3:{sign}.3f} ms"


def baseline(row: dict) -> float | None:
    """The raw put the runtime hop is set against: after the swarm's idle gap (a file saved without
    that rung: back to back)."""
    idle = row.get("zenoh_idle_s")
    return idle if idle is not None else row["zenoh_s"]


def markdown(ladder: list[dict], before: str | None, runs: list[dict]) -> str:
    from benchmarks._results import table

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
    if at is not None:  # the target is stated for a 1 MB activation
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

