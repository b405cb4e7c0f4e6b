"""``splitinfer bench``: planners head to head on the real runtime (one swarm, started once), in
LoadGen's scenarios, with a run folder; or ``--suite paper``, the paper's evaluation redone."""
from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from splitinfer.bench import SCENARIOS
    from splitinfer.cli.options import add_hosts_options, add_renamed, add_scenario_options

    add_scenario_options(parser)
    add_hosts_options(parser)
    g = parser.add_argument_group("bench")
    g.add_argument("--planners", metavar="P1,P2,..",
                   help="planners to compare (default: ppo,ppo-raw,greedy,random,static and the reference "
                        "where affordable; learned ones only where a policy fits); a class of your own is "
                        "package.module:Class or path/to/file.py:Class")
    g.add_argument("--loadgen-scenario", choices=SCENARIOS, default="server",
                   help="LoadGen scenario: one request at a time, Poisson arrivals (--rate), or all at once")
    add_renamed(g, "--scenario", "--loadgen-scenario", "loadgen_scenario",
                " (a scenario is the swarm's: splitinfer scenario, --config)", choices=SCENARIOS)
    g.add_argument("--find-peak", action="store_true",
                   help="server: search each planner's highest sustained rate (p99 within --latency-bound)")
    g.add_argument("--latency-bound", type=float, metavar="S",
                   help="server: the p99 latency a sustained rate keeps (default: one slot)")
    g.add_argument("--repeats", type=int, default=1, help="run the identical workload N times per planner")
    g.add_argument("--policy", metavar="RUN_DIR|FILE.npz|MODEL.zip",
                   help="trained policy for ppo and ppo-raw (a stable-baselines3 model.zip too)")
    g.add_argument("--images", metavar="DIR", help="capture these pictures instead of the built-in set")
    g.add_argument("--out", metavar="DIR", default="bench-runs",
                   help="parent folder of the run folder <time>-<net>/ (default: ./bench-runs)")
    g.add_argument("--loadgen", action="store_true",
                   help="MLPerf LoadGen issues the queries (pip install 'splitinfer[loadgen]'); each request is "
                        "placed when it arrives, positions are planned per slot; its logs go to the run folder")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    g.add_argument("--suite", choices=("paper",), help="regenerate the paper's evaluation (Figures 4-19)")
    g.add_argument("--quick", action="store_true", help="with --suite: a small version in a few minutes")
    g.add_argument("--figures", metavar="FN,..", help="with --suite: only these (e.g. fig11,fig12)")
    g.add_argument("--update", metavar="RUN_DIR", help="with --suite and --figures: re-make those figures into an "
                                                       "earlier suite run folder and regenerate its REPORT.md")
    from splitinfer.dashboard.option import add_dashboard_option

    add_dashboard_option(g)


def run(args: argparse.Namespace) -> int:
    from splitinfer.core.errors import UserError
    from splitinfer.core.extras import require

    require("bench", "matplotlib")  # it draws its figures
    if args.suite:
        if args.dashboard is not None:
            raise UserError("--dashboard watches one swarm: not with --suite")
        # the suite trains policies and runs the MILP reference besides drawing
        require("the paper suite", "stable_baselines3", "sb3_contrib", "gymnasium", "highspy", extra="all")
        from splitinfer.bench.suite import run_suite

        return run_suite(args)
    if args.quick or args.figures:
        raise UserError("--quick and --figures are for --suite paper")
    from splitinfer.bench.runner import BenchConfig, default_planners

    from splitinfer.cli.options import hosts_from_args, scenario_from_args

    scenario = scenario_from_args(args)
    hosts = hosts_from_args(args, scenario.clock)  # refuses netns without root, in one line
    if args.repeats < 1:
        raise UserError("--repeats must be >= 1")
    if args.find_peak and args.loadgen_scenario != "server":
        raise UserError("--find-peak searches a server rate: use it with --loadgen-scenario server")
    if args.latency_bound is not None and not args.latency_bound > 0:
        raise UserError("--latency-bound must be positive")
    if args.rate is not None and args.loadgen_scenario != "server":
        raise UserError(f"--rate sets the server scenario's arrivals, not {args.loadgen_scenario}'s")
    if args.loadgen:
        from splitinfer.bench.loadgen import require_loadgen

        require_loadgen()  # one line saying how to install it
        if scenario.clock == "virtual":
            raise UserError("--loadgen runs on the wall clock: it cannot use the virtual clock (--preset paper)")
        if args.find_peak:
            raise UserError("--find-peak searches with the built-in schedule: drop --loadgen")
    names = tuple(n.strip() for n in args.planners.split(",") if n.strip()) if args.planners else \
        default_planners(scenario)
    conf = BenchConfig(scenario, names, schedule=args.loadgen_scenario,
                       rate=None if args.rate is None else args.rate * scenario.uavs, find_peak=args.find_peak,
                       latency_bound_s=args.latency_bound, repeats=args.repeats, policy=args.policy,
                       images_dir=args.images, hosts=hosts, loadgen=args.loadgen)
    return run_bench(conf, args.out, args.json, dashboard=args.dashboard)


def run_bench(conf, out_parent: str, as_json: bool, argv: list[str] | None = None,
              dashboard: str | None = None) -> int:
    from splitinfer.bench.figures import run_figures
    from splitinfer.bench.metrics import planner_row, verdict
    from splitinfer.bench.progress import BenchProgress
    from splitinfer.bench.report import command_line, make_run_dir, table_text, write_run
    from splitinfer.bench.runner import policy_notes, run_head_to_head, validate_planners
    from splitinfer.dashboard.option import Dashboard
    from splitinfer.runtime.hooks import HookFanout

    from planner.policy.files import served_history, served_line

    planners = validate_planners(conf)  # every planner and policy, before the run folder or the swarm
    s = conf.scenario
    n = len(conf.planners) * conf.repeats * max(s.requests, 1)
    histories = {name: served_history(p) for name, p in planners.items()}  # the learned planners' files
    title = f"splitinfer bench: {s.net}, {s.uavs} UAVs, {', '.join(conf.planners)}" + "".join(
        f"; {served_line(name, h)}" for name, h in histories.items() if h)
    page = None if dashboard is None else Dashboard("bench", dashboard, title, s.uavs, n,
                                                    [k.name for k in s.device_kinds()])
    run_dir = make_run_dir(out_parent, conf.scenario.net)
    if conf.loadgen:
        conf = dataclasses.replace(conf, loadgen_dir=str(run_dir / "loadgen"))
    progress = BenchProgress(n)
    hooks = progress if page is None else HookFanout(progress, page.hooks)

    def on_term(*_):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        sessions, facts = run_head_to_head(conf, hooks)
    except BaseException:
        if page is not None:
            page.stop()
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        progress.close()
    bound = conf.bound_s() if conf.schedule == "server" else None
    rows = [planner_row(n, [x for x in sessions if x.planner == n], s.slot_s, bound) for n in conf.planners]
    for name, peak in facts.get("peaks", {}).items():
        next(r for r in rows if r["planner"] == name)["peak_rate_per_s"] = peak["peak_rate"]
    label = "modeled" if s.clock == "virtual" else "measured"
    config = {"scenario": s.to_json(), "planners": list(conf.planners), "schedule": facts["schedule"],
              "scenario_kind": conf.schedule, "rate_per_s": conf.rate, "repeats": conf.repeats,
              "latency_bound_s": bound, "find_peak": conf.find_peak, "policy": conf.policy, "loadgen": conf.loadgen,
              "figures": label, **facts}
    loads = [v for x in sessions for v in x.extra.get("host_load_1min", [])]
    if loads:
        config["host_load_1min"] = [round(min(loads), 2), round(max(loads), 2)]
    text = verdict(rows) + policy_notes(rows)
    command = command_line(argv)
    note = "virtual clock: modeled times" if s.clock == "virtual" else ""
    figures = run_figures(run_dir, sessions, rows, label, note)
    doc = write_run(run_dir, config, command, sessions, rows, text,
                    {"startups": facts["startups"], "startup_s": facts["startup_s"], "figures": figures,
                     "schedule": facts["schedule"], "peaks": facts.get("peaks")})
    if as_json:
        print(json.dumps(doc, indent=1))
    else:
        sys.stdout.write(table_text(rows, config, text))
        for name, peak in facts.get("peaks", {}).items():
            print(f"peak sustained rate, {name}: {peak['peak_rate']:.3g} requests/s "
                  f"(p99 within {peak['latency_bound_s']:.3g} s; first failing {peak['first_failing_rate']})")
            at = peak.get("at_peak")
            if at and at.get("ratio_median") is not None:
                print(f"  at the peak: measured/predicted median {at['ratio_median']:.3f}, p95 {at['ratio_p95']:.3f} "
                      f"over {at['requests']} requests (dilation F = {at['dilation']:g})")
        for x in sessions:
            if "loadgen" in x.extra:
                lg = x.extra["loadgen"]
                sm = lg["summary"]
                print(f"LoadGen {x.planner} (repeat {x.repeat + 1}): {sm.get('Result is', '?')}, "
                      f"{lg['answered']['completed']} completed / {lg['answered']['failed']} failed; logs in "
                      f"{lg['log_dir']} (wall seconds at {lg['dilation']:g}x dilation)")
        print(f"swarm started {facts['startups']} time(s) ({facts['startup_s']:.1f} s) for "
              f"{len(conf.planners)} planner(s) x {conf.repeats} repeat(s); run folder: {run_dir}")
    if page is not None:
        page.hold()  # until Ctrl-C
    return 0 if all(r["failed"] == 0 for r in rows) else 1
