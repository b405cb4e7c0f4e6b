"""Fidelity benchmark: does the real swarm take as long as the cost model predicts?

Runs the real runtime (worker processes, Zenoh, throttled compute, paced radio) on the default
preset with 5 UAVs. One swarm per net serves every run of every planner and dilation (sessions
of :class:`splitinfer.runtime.coordinator.Coordinator`: workers reset between sessions, start-up
paid once). Per net and planner, ``--runs`` runs (seeds seed, seed + 1, ...) with the dilation
``auto`` picks and again at F = 1 (where auto picked 1 for every run, those runs stand for F = 1
too). Per row: median and p95 of measured/predicted per request (prediction from
splitinfer.core.plan.evaluate with FIFO queueing; the median over runs of each run's figure, the
range over runs in brackets), absorbed host lag (p95 per request), e2e/predicted (the
coordinator's own stopwatch), late jobs / transfers (hops the host ran past their modeled end)
and the dilation used. Targets: median 1.00-1.05 and p95 <= 1.15 with the dilation auto picks.

    python -m benchmarks.fidelity --results                       # everything, about 12 min here
    python -m benchmarks.fidelity --quick                         # a check that it runs (about 2 min)
    python -m benchmarks.fidelity --nets lenet --planners greedy --runs 2 --dilations auto
    python -m benchmarks.fidelity --out runs/fidelity.json        # every run's row as JSON
    python -m benchmarks.fidelity --from runs/a.json,runs/b.json --results   # one table from earlier --out files

With several nets, each net runs in a process of its own (see main()).

Not a test: timings depend on the host (2 cores here, 5 workers + coordinator).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

#: the checkout's root, where a child ``python -m benchmarks.fidelity`` finds the package
ROOT = Path(__file__).resolve().parents[1]

MEDIAN_BAND, P95_MAX = (1.00, 1.05), 1.15
#: The workloads: LeNet 200 requests; AlexNet and VGG16 small. VGG16 takes 27 s a request
#: here, so one a run, issued at once (``on_completion``), not at a random offset in a 60 s slot.
WORKLOADS = {"lenet": {"requests": 200, "slots": 20}, "alexnet": {"requests": 8, "slots": 4},
             "vgg16": {"requests": 1, "slots": 1}}
ISSUE = {"vgg16": "on_completion"}
QUICK = {"lenet": {"requests": 40, "slots": 4}, "alexnet": {"requests": 2, "slots": 1},
         "vgg16": {"requests": 1, "slots": 1}}


def late_counts(records) -> tuple[int, int]:
    """(late jobs, late transfers) of a session, from its requests' hops (a session's workers
    report no counters of their own: they are reset, not stopped, between sessions)."""
    hops = [h for r in records for h in r.hops if h.get("late")]
    return sum(1 for h in hops if h.get("k") == "cpu"), sum(1 for h in hops if h.get("k") == "tx")


def net_scenario(net: str, uavs: int, seed: int, workload: dict):
    """The default preset with ``uavs`` UAVs of ``net``, ``seed`` and ``workload``'s requests and slots."""
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario("default", overrides={"net": net, "uavs": uavs, "seed": seed, **workload})


class NetSwarm:
    """One 5-UAV swarm for one net, serving a session per (planner, dilation, seed)."""

    def __init__(self, net: str, workload: dict, uavs: int = 5) -> None:
        from splitinfer.runtime.coordinator import Coordinator, LaunchConfig

        self.net, self.workload, self.uavs = net, workload, uavs
        self.coordinator = Coordinator(LaunchConfig(self.scenario(0), time_dilation="auto",
                                                    swarm=f"fidelity-{net}"))

    def scenario(self, seed: int):
        return net_scenario(self.net, self.uavs, seed, self.workload)

    def __enter__(self) -> "NetSwarm":
        t0 = time.monotonic()
        self.coordinator.open()
        self.startup_s = time.monotonic() - t0
        return self

    def __exit__(self, *exc) -> None:
        self.coordinator.close()

    def run(self, planner: str, dilation: str, seed: int) -> dict:
        from planner.planners.registry import make_planner
        from splitinfer.core.workload import make_workload

        c = self.coordinator
        scenario = self.scenario(seed)
        c.use_dilation(dilation if dilation == "auto" else float(dilation))
        t0 = time.monotonic()
        res = c.session(make_planner(planner, scenario), make_workload(scenario, len(c.images)),
                        issue=ISSUE.get(self.net, "at_offset"), scenario=scenario)
        s = res.summary
        late_jobs, late_transfers = late_counts(res.records)
        return {
            "net": self.net, "planner": planner, "dilation_asked": dilation, "dilation": s["dilation"],
            "dilation_why": s.get("dilation_why", ""), "seed": seed, **self.workload,
            "completed": s["completed"], "failed": s["failed"], "failure_reasons": s["failure_reasons"],
            "median_ratio": s["median_ratio"], "ratio_p95": s["ratio_p95"],
            "lag_request_p95_s": s["absorbed_lag"]["request_p95_s"], "lag_hop_p95_s": s["absorbed_lag"]["hop_p95_s"],
            "lag_share": s["absorbed_lag"]["share"],
            "e2e_ratio_p50": s["e2e_ratio_p50"], "e2e_ratio_p95": s["e2e_ratio_p95"],
            "late_jobs": late_jobs, "late_transfers": late_transfers,
            "matches_reference": s["matches_reference"], "warnings": s["warnings"],
            "wall_s": time.monotonic() - t0,
            "policy": s.get("policy"),  # a learned planner's policy file and what trained it (None for others)
        }


def _med(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if r[key] is not None]
    return statistics.median(vals) if vals else None


def aggregate(rows: list[dict]) -> dict:
    """One table row from several runs: the median over runs of each run's figure, and the range."""
    med = [r["median_ratio"] for r in rows if r["median_ratio"] is not None]
    p95 = [r["ratio_p95"] for r in rows if r["ratio_p95"] is not None]
    return {
        "net": rows[0]["net"], "planner": rows[0]["planner"], "dilation_asked": rows[0]["dilation_asked"],
        "dilations": sorted({r["dilation"] for r in rows}), "runs": len(rows),
        "requests": rows[0]["requests"],
        "median_ratio": _med(rows, "median_ratio"), "median_range": (min(med), max(med)) if med else None,
        "ratio_p95": _med(rows, "ratio_p95"), "p95_range": (min(p95), max(p95)) if p95 else None,
        "lag_request_p95_s": _med(rows, "lag_request_p95_s"), "e2e_ratio_p50": _med(rows, "e2e_ratio_p50"),
        "late_jobs": sum(r["late_jobs"] for r in rows), "late_transfers": sum(r["late_transfers"] for r in rows),
        "failed": sum(r["failed"] for r in rows), "completed": sum(r["completed"] for r in rows),
        "warned": sum(1 for r in rows if r["warnings"]),
    }


def verdict(a: dict) -> str:
    m, p = a["median_ratio"], a["ratio_p95"]
    if m is None:
        return "NO DATA"
    ok = MEDIAN_BAND[0] - 1e-3 <= m <= MEDIAN_BAND[1] and p <= P95_MAX and not a["failed"]
    return "PASS" if ok else "FAIL"


def markdown(aggs: list[dict], title: str) -> str:
    def f(v, d=3):
        return "-" if v is None else f"{v:.{d}f}"

    lines = [title, "",
             "| net | planner | dilation F | runs x requests | median measured/predicted (range) | p95 (range) | "
             "absorbed lag p95 / request | e2e/predicted | late jobs / transfers (all runs) | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for a in aggs:
        dil = ", ".join(f"{d:g}" for d in a["dilations"])
        mr, pr = a["median_range"] or (None, None), a["p95_range"] or (None, None)
        lag = a["lag_request_p95_s"]
        fails = f" ({a['failed']} failed)" if a["failed"] else ""
        lines.append(f"| {a['net']} | {a['planner']} | {dil} | {a['runs']} x {a['requests']}{fails} | "
                     f"{f(a['median_ratio'])} ({f(mr[0])}-{f(mr[1])}) | {f(a['ratio_p95'])} ({f(pr[0])}-{f(pr[1])}) | "
                     f"{'-' if lag is None else f'{lag * 1e3:.3f} ms'} | {f(a['e2e_ratio_p50'])} | "
                     f"{a['late_jobs']} / {a['late_transfers']} | {verdict(a)} |")
    return "\n".join(lines)


def _split(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def run_net(net: str, planners: list[str], dilations: list[str], runs: int, seed: int, workload: dict,
            log) -> tuple[list[dict], list[dict], float, list[dict]]:
    """Every planner x dilation x run of one net on one swarm: (rows, aggregates, start-up seconds,
    the planners not run and why: a learned planner with no policy for the net)."""
    from planner.planners.registry import validate
    from splitinfer.core.errors import UserError

    rows, aggs, skipped = [], [], []
    for planner in planners:
        try:
            validate([planner], net_scenario(net, 5, seed, workload))
        except UserError as exc:
            skipped.append({"net": net, "planner": planner, "why": str(exc)})
            log(f"{net}: {planner} not run: {exc}")
    planners = [p for p in planners if p not in {x["planner"] for x in skipped}]
    if not planners:
        return rows, aggs, 0.0, skipped
    with NetSwarm(net, workload) as swarm:
        log(f"{net}: swarm of 5 UAVs ready in {swarm.startup_s:.1f} s")
        for planner in planners:
            auto_chose: set[float] = set()
            for dilation in dilations:
                group = []
                if dilation != "auto" and auto_chose == {float(dilation)}:
                    # auto picked this factor in every run: those runs stand for it
                    group = [dict(r, dilation_asked=dilation) for r in rows
                             if r["planner"] == planner and r["dilation_asked"] == "auto"]
                for k in range(0 if group else runs):
                    row = swarm.run(planner, dilation, seed + k)
                    log(f"{net:8s} {planner:6s} F={row['dilation']:<5g} seed {row['seed']}: median "
                        f"{_fmt(row['median_ratio'])} p95 {_fmt(row['ratio_p95'])} lag p95 "
                        f"{_fmt(row['lag_request_p95_s'], 1e3)} ms e2e/pred {_fmt(row['e2e_ratio_p50'])} "
                        f"late {row['late_jobs']}/{row['late_transfers']} failed {row['failed']} "
                        f"({row['wall_s']:.0f} s)")
                    if row["dilation_why"] and dilation == "auto":
                        log(f"         {row['dilation_why']}")
                    group.append(row)
                rows += [r for r in group if r not in rows]
                if dilation == "auto":
                    auto_chose = {r["dilation"] for r in group}
                a = aggregate(group)
                aggs.append(a)
                log(f"  -> {net} {planner} dilation {dilation}: median {_fmt(a['median_ratio'])} "
                    f"p95 {_fmt(a['ratio_p95'])} over {a['runs']} runs: {verdict(a)}")
    return rows, aggs, swarm.startup_s, skipped


def _fmt(v, scale: float = 1.0) -> str:
    return "-" if v is None else f"{v * scale:.3f}"


def main(argv: list[str] | None = None) -> int:
    from splitinfer.cli import DefaultsFormatter

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=DefaultsFormatter)
    p.add_argument("--nets", help="default: lenet,alexnet,vgg16 (--quick: lenet,alexnet)")
    p.add_argument("--planners", default="greedy,ppo")
    p.add_argument("--dilations", default="auto,1", help="auto and/or factors, comma-separated")
    p.add_argument("--runs", type=int, help="runs per net, planner and dilation (default 5; --quick 1)")
    p.add_argument("--quick", action="store_true", help="1 run of small workloads: checks that it runs")
    p.add_argument("--seed", type=int, default=0, help="first seed; run k uses seed + k")
    p.add_argument("--out", help="write every run's row and the aggregates as JSON")
    p.add_argument("--results", action="store_true", help="rewrite this script's section of benchmarks/RESULTS.md")
    p.add_argument("--from", dest="from_", metavar="JSON,...",
                   help="render the table from earlier --out files instead of running")
    args = p.parse_args(argv)
    nets = _split(args.nets or ("lenet,alexnet" if args.quick else "lenet,alexnet,vgg16"))
    runs = args.runs or (1 if args.quick else 5)
    unknown = [n for n in nets if n not in WORKLOADS]
    if unknown or runs < 1:
        print(f"error: nets are {', '.join(WORKLOADS)}; --runs >= 1", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    rows, aggs = [], []

    def log(line: str) -> None:
        print(f"[{time.monotonic() - t0:6.0f} s] {line}", flush=True)

    from benchmarks._results import Measurement

    walls, skipped = [], []
    measured: list[dict] = []  # when each net's runs measured, at what load (stamped into RESULTS.md)
    if args.from_:
        for f in _split(args.from_):
            d = json.loads(Path(f).read_text())
            rows += d["runs"]
            aggs += d["aggregates"]
            walls.append(d["wall_s"])
            measured += d.get("measured", [])
            skipped += d.get("skipped", [])
    elif len(nets) > 1:
        measuring = Measurement()
        # each net in a process of its own: in one process, a second swarm after a first had
        # closed lost 7-8 of every 8 AlexNet requests (large activations) here, while the same
        # sessions passed in a fresh process
        import subprocess
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            for net in nets:
                out = Path(tmp) / f"{net}.json"
                cmd = [sys.executable, "-m", "benchmarks.fidelity", "--nets", net, "--planners", args.planners,
                       "--dilations", args.dilations, "--runs", str(runs), "--seed", str(args.seed),
                       "--out", str(out)] + (["--quick"] if args.quick else [])
                subprocess.run(cmd, check=False, cwd=ROOT)
                if not out.exists():
                    print(f"error: the {net} runs wrote no results", file=sys.stderr)
                    return 1
                d = json.loads(out.read_text())
                rows += d["runs"]
                aggs += d["aggregates"]
                skipped += d.get("skipped", [])
        measured.append(measuring.stop())
    else:
        net = nets[0]
        measuring = Measurement()
        r, a, _, skipped = run_net(net, _split(args.planners), _split(args.dilations), runs, args.seed,
                                   (QUICK if args.quick else WORKLOADS)[net], log)
        measured.append(measuring.stop())
        rows += r
        aggs += a
    wall = sum(walls) if args.from_ else time.monotonic() - t0
    text = render(rows, aggs, wall, skipped)
    print("\n" + text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # e.g. runs/, which .gitignore covers
        Path(args.out).write_text(json.dumps({"runs": rows, "aggregates": aggs, "wall_s": wall, "measured": measured,
                                              "skipped": skipped, "markdown": text}, indent=1))
    if args.results:
        from benchmarks._results import update_section

        update_section("fidelity", text, measured=measured)
    return 0 if all(verdict(a) == "PASS" for a in aggs if a["dilation_asked"] == "auto") else 1


def render(rows: list[dict], aggs: list[dict], wall: float, skipped: list[dict] = ()) -> str:
    nets = list(dict.fromkeys(r["net"] for r in rows))
    first = {n: next(r for r in rows if r["net"] == n) for n in nets}
    work = ", ".join(f"{n} {first[n]['requests']} request{'s' if first[n]['requests'] != 1 else ''} over "
                     f"{first[n]['slots']} slot{'s' if first[n]['slots'] != 1 else ''}" for n in nets)
    took = f"{wall / 60:.1f} min in all"
    note = (f"5 UAVs, default preset, {work} a run{' (VGG16: issued at once)' if 'vgg16' in nets else ''}; "
            f"one swarm per net for every run; {took}. Per row the median over runs of each run's median and "
            "p95 of measured/predicted per request (range over runs in brackets). Targets: median "
            f"{MEDIAN_BAND[0]:.2f}-{MEDIAN_BAND[1]:.2f}, p95 <= {P95_MAX:.2f}, with the dilation auto picks.")
    auto = [a for a in aggs if a["dilation_asked"] == "auto"]
    fixed = [a for a in aggs if a["dilation_asked"] != "auto"]
    parts = [note]
    if auto:
        parts += ["", markdown(auto, "**With `--time-dilation auto`** (the F it chose per run):")]
    if fixed:
        same = [f"{a['net']} {a['planner']}" for a in fixed if any(
            b["net"] == a["net"] and b["planner"] == a["planner"] and b["dilations"] == a["dilations"] for b in auto)]
        tail = (f" ({', '.join(same)}: auto chose F = 1 in every run, so these rows are those runs)" if same else "")
        parts += ["", markdown(fixed, f"**At a fixed F** (what dilation buys){tail}:")]
    firsts = {}
    for r in rows:
        key = (r["net"], r["planner"])
        if r["dilation_asked"] == "auto" and (key not in firsts or r["seed"] < firsts[key]["seed"]):
            firsts[key] = r
    if firsts:
        parts += ["", "auto's reason in each row's first run:", ""]
        parts += [f"- {n} {pl}: {r['dilation_why']}" for (n, pl), r in firsts.items()]
    from benchmarks._results import policy_notes

    parts += policy_notes({f"{r['net']} {r['planner']}": r["policy"] for r in rows if r.get("policy")})
    if skipped:  # a learned planner with no policy for the net
        parts += ["", "Not run: " + "; ".join(f"{x['net']} {x['planner']}: {x['why']}" for x in skipped) + "."]
    return "\n".join(parts)


if __name__ == "__main__":
    sys.exit(main())
