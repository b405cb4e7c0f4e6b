"""Fidelity under load: measured/predicted latency at the Server scenario's highest sustained rate.

Per net, one 5-UAV swarm (default preset, real clock, ``--time-dilation auto`` as ``bench`` runs
it): the peak search of ``splitinfer bench --find-peak`` (:func:`splitinfer.bench.runner.find_peak`:
Poisson arrivals, the rate doubled until the measured p99 leaves the latency bound of one slot,
then bisected), then ``--repeats`` more sessions of the identical schedule at the peak rate. Per
session: measured/predicted per request (median, p95; the prediction is the shared cost model's
FIFO-queued latency, :func:`splitinfer.core.plan.evaluate`), measured and predicted p99, the dilation F
auto chose, the host lag the emulated timeline absorbed (share of the measured time), the
coordinator's own stopwatch against the prediction (e2e/predicted), hops that ran past their
modeled end, and how busy the host's cores were during the session (``/proc/stat``: every process
of the machine, not only the swarm's). Target: median 1.00-1.05 at the peak (the fidelity
benchmark's band).

    python -m benchmarks.peak_fidelity                           # lenet and alexnet, about 6 min here
    python -m benchmarks.peak_fidelity --nets lenet --slots 4 --repeats 1 --no-results   # a check that it runs
    python -m benchmarks.peak_fidelity --out runs/peak.json      # every session's row as JSON too
    python -m benchmarks.peak_fidelity --from runs/peak-lenet.json,runs/peak-alexnet.json

With several nets, each net runs in a process of its own (as benchmarks/fidelity.py does: a second
swarm in one process lost AlexNet requests). Not a test: timings depend on the host.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

from benchmarks.fidelity import MEDIAN_BAND, P95_MAX  # one band for both benchmarks
from splitinfer.core.report import percent

#: the checkout's root, where a child ``python -m benchmarks.peak_fidelity`` finds the package
ROOT = Path(__file__).resolve().parents[1]

NETS = ("lenet", "alexnet")
#: Slots per session (each a server run of Poisson arrivals): fewer than bench's defaults (LeNet 25,
#: AlexNet 6) so that a search of about ten sessions plus the repeats takes minutes on 2 cores;
#: at LeNet's peak auto dilates 50-100-fold, so 10 slots of 10 ms last 5-10 s of wall time and hold
#: about 300 requests; AlexNet's 3 slots of 4 s run at F = 1 and hold 20-30.
PEAK_SLOTS = {"lenet": 10, "alexnet": 3, "vgg16": 1}


def cpu_ticks() -> tuple[int, int]:
    """(busy, total) jiffies of all cores since boot, from /proc/stat's first line (guest time is
    in user time already)."""
    with open("/proc/stat") as fh:
        vals = [int(x) for x in fh.readline().split()[1:9]]
    idle = vals[3] + vals[4]  # idle + iowait
    return sum(vals) - idle, sum(vals)


def proc_ticks(pids) -> int:
    """utime + stime jiffies of these processes (all their threads); a gone process counts 0."""
    total = 0
    for pid in set(pids):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            pass
    return total


class Metered:
    """Wraps a SwarmBench's ``session`` so that each session keeps how busy both cores were (every
    process of the host), how much of that the swarm itself (coordinator and workers) used, and
    the load average at its end."""

    def __init__(self, bench) -> None:
        self.bench, self.inner, self.seen = bench, bench.session, []
        bench.session = self

    def _pids(self) -> list[int]:
        return [os.getpid()] + [h["pid"] for h in self.bench.coordinator.worker_facts().values() if h.get("pid")]

    def __call__(self, *a, **kw):
        pids = self._pids()
        b0, t0 = cpu_ticks()
        s0 = proc_ticks(pids)
        sess = self.inner(*a, **kw)
        b1, t1 = cpu_ticks()
        s1 = proc_ticks(pids)
        self.seen.append({"cpu_busy": (b1 - b0) / max(t1 - t0, 1), "swarm_cpu": (s1 - s0) / max(t1 - t0, 1),
                          "load_1min": os.getloadavg()[0]})
        return sess


def scenario_for(net: str, seed: int, slots: int | None):
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario("default", overrides={"net": net, "uavs": 5, "seed": seed, "slots": slots or PEAK_SLOTS[net]})


def run_net(net: str, planner: str, repeats: int, seed: int, slots: int | None, dilations: list[str], log) -> list[dict]:
    """Per dilation (``auto`` or a factor): the peak search and the repeats at the peak, all on one swarm."""
    from planner.policy.files import served_history
    from splitinfer.bench.runner import BenchConfig, SwarmBench, find_peak, validate_planners

    scenario = scenario_for(net, seed, slots)
    conf = BenchConfig(scenario, (planner,), schedule="server", find_peak=True)
    made = validate_planners(conf)
    out = []
    t0 = time.monotonic()
    with SwarmBench(conf) as bench:
        startup = time.monotonic() - t0
        log(f"{net}: swarm of 5 UAVs ready in {startup:.1f} s")
        meter = Metered(bench)
        for dil in dilations:
            if dil != "auto" and out and all(p["dilation"] == float(dil) for p in out[0]["at_peak"] + out[0]["peak"]["probes"]
                                                if p.get("dilation") is not None):
                log(f"{net}: auto chose F = {dil} in every session: no separate F = {dil} search")
                continue
            t1 = time.monotonic()
            bench.coordinator.use_dilation(dil if dil == "auto" else float(dil))
            log(f"{net}: searching {planner}'s peak at dilation {dil}")
            seen = len(meter.seen)
            peak = find_peak(bench, conf, planner, made[planner])
            run = iter(meter.seen[seen:])
            for p in peak["probes"]:
                if p["requests"]:
                    p.update(next(run))
                log(f"{net} F {dil} probe {p['rate']:g}/s: {_probe_line(p)}")
            at = [] if peak["peak_rate"] <= 0 else repeat_at(bench, conf, planner, made[planner], peak["peak_rate"],
                                                              repeats, meter, lambda k, p: log(
                                                                  f"{net} F {dil} at the peak, repeat {k + 1}: {_probe_line(p)}"))
            out.append({"net": net, "planner": planner, "seed": seed, "slots": scenario.slots,
                        "slot_s": scenario.slot_s, "dilation_asked": dil,
                        "base_rate": scenario.requests / (scenario.slots * scenario.slot_s), "startup_s": startup,
                        "peak": peak, "at_peak": at, "wall_s": time.monotonic() - t1 + (startup if not out else 0.0),
                        "policy": served_history(made[planner])})  # a learned planner's file, what trained it
    return out


def repeat_at(bench, conf, planner: str, made, rate: float, repeats: int, meter: Metered, log) -> list[dict]:
    """``repeats`` sessions of the identical server schedule at ``rate``; a probe-like row each."""
    from splitinfer.bench.metrics import planner_row
    from splitinfer.bench.runner import fresh_planner, probe_fidelity, schedule_for

    sched = schedule_for(conf, bench.n_images, rate)
    rows = []
    for k in range(repeats):
        sess = bench.session(planner, fresh_planner(made, conf, planner), sched, k, extra_requests=True)
        row = planner_row(planner, [sess], conf.scenario.slot_s, conf.bound_s())
        p = {"rate": rate, "requests": row["requests"], "sustained": row["sustained"], "p99_s": row["measured_p99_s"],
             "failed": row["failed"], **probe_fidelity(sess), **meter.seen[-1],
             "dilation_why": sess.summary.get("dilation_why", "")}
        rows.append(p)
        log(k, p)
    return rows


def _f(v, d: int = 3) -> str:
    return "-" if v is None else f"{v:.{d}f}"


def _ms(v) -> str:
    return "-" if v is None else f"{v * 1e3:.2f}" if v < 1 else f"{v * 1e3:.0f}"


def _probe_line(p: dict) -> str:
    return (f"{p['requests']} requests, p99 {_ms(p['p99_s'])} ms (predicted {_ms(p.get('predicted_p99_s'))}), "
            f"sustained {p['sustained']}, measured/predicted median {_f(p.get('ratio_median'))} p95 "
            f"{_f(p.get('ratio_p95'))}, F {p.get('dilation')}, e2e/pred {_f(p.get('e2e_ratio_p50'))}, "
            f"host CPU {100 * p.get('cpu_busy', 0):.0f} % (swarm {100 * p.get('swarm_cpu', 0):.0f} %)")


def summary(res: dict) -> dict:
    """The at-peak figures over the repeats: median of the per-session medians and p95s, ranges;
    the verdict (the target is for ``auto``; a fixed F's row says what it shows)."""
    at = [p for p in res["at_peak"] if p.get("ratio_median") is not None]
    med = [p["ratio_median"] for p in at]
    p95 = [p["ratio_p95"] for p in at]
    out = {"runs": len(at), "median": statistics.median(med) if med else None,
           "median_range": (min(med), max(med)) if med else None,
           "p95": statistics.median(p95) if p95 else None, "p95_range": (min(p95), max(p95)) if p95 else None}
    ok = out["median"] is not None and MEDIAN_BAND[0] - 1e-3 <= out["median"] <= MEDIAN_BAND[1]
    out["verdict"] = "NO DATA" if out["median"] is None else ("PASS" if ok else "FAIL") if \
        res.get("dilation_asked", "auto") == "auto" else ("within band" if ok else "outside band")
    return out


def render(results: list[dict], wall: float) -> str:
    slots = ", ".join(f"{r['slots']} for {r['net']}" for r in results if _asked(r) == "auto")
    lines = [f"`splitinfer bench --loadgen-scenario server --find-peak` (the runner's `find_peak`), 5 UAVs, default preset, "
             "greedy; latency bound one slot (p99). One search with `--time-dilation auto` (as bench runs), one "
             "at F = 1 (no dilation: what the host itself sustains) where auto chose another F; each followed by "
             "the identical schedule again at its peak rate. measured/predicted per request against the cost model's "
             "FIFO-queued prediction; e2e/predicted is the coordinator's stopwatch (capture sent to decision "
             "received); host CPU: share of both cores busy during the session (every process on the machine; in "
             "brackets the swarm's own processes, coordinator and workers). "
             f"Target (auto): median {MEDIAN_BAND[0]:.2f}-{MEDIAN_BAND[1]:.2f} at the peak (p95 shown beside the "
             f"fidelity benchmark's {P95_MAX:.2f}). {wall / 60:.1f} min in all. The auto search is the one "
             "`splitinfer bench --net NET --slots N --planners greedy --find-peak` runs "
             f"(N = {slots}).", "",
             "**At the peak** (median over the repeats of each session's figure, range in brackets):", "",
             "| net | planner | dilation | slots | base rate | peak rate (first failing) | runs x requests | median measured/predicted | "
             "p95 | dilation F | p99 measured / predicted | absorbed lag share | e2e/predicted | host CPU | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        s, pk, at = summary(r), r["peak"], r["at_peak"]
        first = pk["first_failing_rate"]
        mr, pr = s["median_range"] or (None, None), s["p95_range"] or (None, None)
        med = lambda k: statistics.median([p[k] for p in at if p.get(k) is not None]) if any(  # noqa: E731
            p.get(k) is not None for p in at) else None
        dil = ", ".join(sorted({f"{p['dilation']:g}" for p in at if p.get("dilation")}))
        lag = med("lag_share")
        lines.append(
            f"| {r['net']} | {r['planner']} | {_asked(r)} | {r['slots']} x {r['slot_s']:g} s | {r['base_rate']:g}/s | "
            f"**{pk['peak_rate']:g}/s** ({'capped' if first is None else f'{first:g}/s'}) | "
            f"{len(at)} x {at[0]['requests'] if at else 0} | {_f(s['median'])} ({_f(mr[0])}-{_f(mr[1])}) | "
            f"{_f(s['p95'])} ({_f(pr[0])}-{_f(pr[1])}) | {dil or '-'} | {_ms(med('p99_s'))} / "
            f"{_ms(med('predicted_p99_s'))} ms | {'-' if lag is None else f'{100 * lag:.1f} %'} | "
            f"{_f(med('e2e_ratio_p50'))} | {percent(med('cpu_busy'))} ({percent(med('swarm_cpu'))}) | {s['verdict']} |")
    for r in results:
        lines += ["", f"Peak search, {r['net']} {r['planner']}, {_asked(r)} (in the order probed):", "",
                  "| rate | requests | sustained | p99 measured / predicted (ms) | median measured/predicted | p95 | F | "
                  "absorbed lag share | e2e/predicted | late jobs / transfers | host CPU | load (1 min) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for p in r["peak"]["probes"]:
            lag = p.get("lag_share")
            lines.append(f"| {p['rate']:g}/s | {p['requests']} | {'yes' if p['sustained'] else 'no'} | "
                         f"{_ms(p['p99_s'])} / {_ms(p.get('predicted_p99_s'))} | {_f(p.get('ratio_median'))} | "
                         f"{_f(p.get('ratio_p95'))} | {p.get('dilation') or '-'} | "
                         f"{'-' if lag is None else f'{100 * lag:.1f} %'} | {_f(p.get('e2e_ratio_p50'))} | "
                         f"{p.get('late_jobs', '-')} / {p.get('late_transfers', '-')} | {percent(p.get('cpu_busy'))} "
                         f"({percent(p.get('swarm_cpu'))}) | "
                         f"{_f(p.get('load_1min'), 1)} |")
        lines += ["", agreement(r)]
    why = [(r["net"], r["at_peak"][0]["dilation_why"]) for r in results if r["at_peak"] and _asked(r) == "auto"]
    if why:
        lines += ["", "auto's reason at the peak (first repeat):", ""] + [f"- {n}: {w}" for n, w in why]
    from benchmarks._results import policy_notes

    lines += policy_notes({f"{r['net']} {r['planner']}": r["policy"] for r in results if r.get("policy")})
    return "\n".join(lines)


def agreement(r: dict) -> str:
    """Whether the runtime's sustained verdict of each probe is the cost model's (its predicted p99
    within the bound, every request completed): where they differ, the runtime, not the model, set the peak."""
    bound = r["peak"]["latency_bound_s"]
    probes = [p for p in r["peak"]["probes"] if p["requests"] and p.get("predicted_p99_s") is not None]
    differ = [p for p in probes if p["sustained"] != (p["predicted_p99_s"] <= bound and not p["failed"])]
    if not differ:
        return (f"The model agrees with every one of the {len(probes)} probes (sustained where its predicted p99 is "
                "within the bound, not where it is not): the measured peak is the model's.")
    return (f"The model disagrees at {len(differ)} of {len(probes)} probes: " + ", ".join(
        f"{p['rate']:g}/s (measured p99 {_ms(p['p99_s'])} ms, predicted {_ms(p['predicted_p99_s'])} ms)" for p in differ)
        + ": there the runtime and the host, not the model, set the limit.")


def _asked(r: dict) -> str:
    d = r.get("dilation_asked", "auto")
    return "auto" if d == "auto" else f"F = {d}"


def _split(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def main(argv: list[str] | None = None) -> int:
    from splitinfer.cli import DefaultsFormatter

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=DefaultsFormatter)
    p.add_argument("--nets", default=",".join(NETS))
    p.add_argument("--planner", default="greedy")
    p.add_argument("--repeats", type=int, default=3, help="sessions at the peak rate after the search")
    p.add_argument("--slots", type=int, help=f"slots per session (default: {PEAK_SLOTS})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dilations", default="auto,1",
                   help="auto and/or factors: one peak search each (a factor auto chose everywhere is not searched again)")
    p.add_argument("--out", help="write every session's row as JSON")
    p.add_argument("--results", action="store_true", help="(the default) rewrite this script's section of RESULTS.md")
    p.add_argument("--no-results", action="store_true", help="leave benchmarks/RESULTS.md alone")
    p.add_argument("--from", dest="from_", metavar="JSON,...", help="render earlier --out files instead of running")
    args = p.parse_args(argv)
    nets = _split(args.nets)
    if any(n not in ("lenet", "alexnet", "vgg16") for n in nets) or args.repeats < 0 or (args.slots or 1) < 1:
        print("error: nets are lenet, alexnet, vgg16; --repeats >= 0; --slots >= 1", file=sys.stderr)
        return 2
    t0 = time.monotonic()

    def log(line: str) -> None:
        print(f"[{time.monotonic() - t0:6.0f} s] {line}", flush=True)

    results: list[dict] = []
    if args.from_:
        for f in _split(args.from_):
            results += json.loads(Path(f).read_text())["results"]
    elif len(nets) > 1:
        import subprocess
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            for net in nets:
                out = Path(tmp) / f"{net}.json"
                cmd = [sys.executable, "-m", "benchmarks.peak_fidelity", "--nets", net, "--planner", args.planner,
                       "--repeats", str(args.repeats), "--seed", str(args.seed), "--dilations", args.dilations,
                       "--out", str(out), "--no-results"]  # the parent writes the one section
                subprocess.run(cmd + (["--slots", str(args.slots)] if args.slots else []), check=False, cwd=ROOT)
                if not out.exists():
                    print(f"error: the {net} runs wrote no results", file=sys.stderr)
                    return 1
                results += json.loads(out.read_text())["results"]
    else:
        results += run_net(nets[0], args.planner, args.repeats, args.seed, args.slots, _split(args.dilations), log)
    wall = sum(r["wall_s"] for r in results)
    text = render(results, wall)
    print("\n" + text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"results": results, "markdown": text}, indent=1))
    if not args.no_results:
        from benchmarks._results import update_section

        update_section("peak_fidelity", text)
    return 0 if all(summary(r)["verdict"] == "PASS" for r in results if _asked(r) == "auto") else 1


if __name__ == "__main__":
    sys.exit(main())
