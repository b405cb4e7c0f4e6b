"""``splitinfer launch``: start a swarm of emulated UAV workers and run a scenario on it.

With no flags it runs the default scenario (``splitinfer scenario`` shows it; the per-net
workloads are :mod:`splitinfer.core.defaults`): AlexNet on a 5x5 grid of 20 m cells with two hot cells
and mixed Raspberry-Pi-class devices, 24 requests over 6 slots of 4 s, about a minute including
start-up. Progress goes to stderr, the summary to stdout (a table, or JSON with ``--json``);
``--record FILE.json`` writes the config (the scenario and its derived values, as ``scenario --json``
prints them), every request's record and the summary as JSON.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from splitinfer.cli.options import add_hosts_options, add_run_options, add_scenario_options

    add_scenario_options(parser)
    add_run_options(parser)
    add_hosts_options(parser)
    g = parser.add_argument_group("swarm")
    g.add_argument("--external", action="store_true",
                   help="do not start workers: wait for --uavs 'splitinfer worker' processes to join")
    g.add_argument("--listen", metavar="ENDPOINT",
                   help="the hub endpoint workers connect to (default tcp/127.0.0.1 on a free port; "
                        "for other hosts e.g. tcp/0.0.0.0:7447)")
    g.add_argument("--router", action="store_true",
                   help="a star: this coordinator is the swarm's Zenoh router and every worker connects to it "
                        "alone (UAVs need not reach each other; with --hosts netns none can)")
    g.add_argument("--hub", metavar="ENDPOINT",
                   help="a star through a Zenoh router run elsewhere (splitinfer hub), e.g. tcp/10.0.0.5:7447: "
                        "this coordinator and its workers connect to it alone")
    g.add_argument("--swarm", default="swarm", help="swarm name (key prefix); workers must use the same")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout instead of a table")
    g.add_argument("--join-timeout", type=float, default=120.0, metavar="S",
                   help="seconds to wait for every worker to join")
    g.add_argument("--slot-timeout", type=float, metavar="S",
                   help="seconds after a slot's last capture before its unfinished requests fail")
    g.add_argument("--uavs-per-process", type=int, metavar="N",
                   help="emulated UAVs hosted by each worker process (default: from the cores and memory, "
                        "one per process for small swarms)")
    g.add_argument("--start-method", choices=("fork", "spawn"), default="fork",
                   help="fork (default): workers fork from a server that imported torch once, started before "
                        "launch's own imports (seconds faster, shared pages); spawn: a fresh interpreter per "
                        "worker process")
    g.add_argument("--secret-file", metavar="FILE",
                   help="the swarm secret (default: $SPLITINFER_SECRET; without --external, a fresh one)")
    g.add_argument("--tls", action="store_true",
                   help="encrypt every link: mutual TLS with a certificate per member from a CA made from the secret, "
                        "and Zenoh access control limiting each UAV to its own keys (one UAV per worker process; "
                        "external workers: splitinfer credential --tls)")
    g.add_argument("--lease", type=float, default=2.0, metavar="S",
                   help="a worker frozen this long leaves the roster (Zenoh link lease)")
    g.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault, seconds after the first slot starts: kill:UAV@S, freeze:UAV@S+D "
                        "or join:UAV@S (repeatable; a UAV whose first fault is a join starts late)")
    from splitinfer.dashboard.option import add_dashboard_option

    add_dashboard_option(g)


def run(args: argparse.Namespace) -> int:
    from devices.zconf import check_endpoint
    from planner.planners.registry import LEARNED, default_planner, validate
    from splitinfer.cli.options import hosts_from_args, scenario_from_args, time_dilation_arg, writable_path
    from splitinfer.cli.scenario_cmd import derived
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.progress import RichProgress

    scenario = scenario_from_args(args)
    writable_path(args.record, "--record", make_parents=True)
    hosts = hosts_from_args(args, scenario.clock)  # refuses netns without root, in one line
    if scenario.weights:  # on this host; workers on other hosts check their own copy
        from splitinfer.core.weights import validate_weights

        validate_weights(scenario.net, scenario.weights)
    if args.images:  # before the planner's lines, not after them
        from splitinfer.runtime.prechecks import check_images

        check_images(scenario, args.images)
    for endpoint in (args.listen, args.hub):
        if endpoint:
            check_endpoint(endpoint)
    if args.join_timeout <= 0 or (args.slot_timeout is not None and args.slot_timeout <= 0):
        raise UserError("--join-timeout and --slot-timeout must be positive")
    if args.uavs_per_process is not None and args.uavs_per_process < 1:
        raise UserError(f"--uavs-per-process must be at least 1, got {args.uavs_per_process}")
    if args.tls and args.hub:
        raise UserError("--tls with --hub: splitinfer hub's links are not TLS; use --router (this coordinator "
                        "is the router, with the swarm's certificates and access-control rules)")
    if args.tls and (args.uavs_per_process or 1) > 1:
        raise UserError("--tls runs one UAV per worker process (a certificate names one member): "
                        "drop --uavs-per-process")
    if not 0.1 <= args.lease <= 60:
        raise UserError(f"--lease must be between 0.1 and 60 s, got {args.lease}")
    dilation = time_dilation_arg(args.time_dilation)  # a bad one is refused before the planner is loaded
    from splitinfer.core import secret

    key = secret.resolve(args.secret_file, generate=not args.external and not args.hub)  # a hub holds one already
    from splitinfer.runtime.faults import parse_fault

    faults = [parse_fault(f, scenario.uavs) for f in args.fault]
    if faults and args.external:
        raise UserError("--fault needs workers that launch starts (not --external)")
    if args.start_method == "fork" and not args.external and hosts.hosts == "local":
        from devices.launcher import start_fork_server_early

        start_fork_server_early()  # it imports torch while this process imports and checks the rest
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch  # imports torch
    planner = args.planner or ("ppo" if args.policy else default_planner(scenario))
    if args.policy and planner not in LEARNED:
        raise UserError(f"--policy is for --planner ppo or a2c (or their -raw twins), not {planner}")
    validate([planner], scenario, {LEARNED.get(planner): args.policy})  # before any worker starts
    if args.planner is None and not args.policy:
        print(f"splitinfer launch: planner {planner} "
              + ("(a bundled policy fits this scenario)" if planner in ("ppo", "imitation") else
                 "(no bundled ppo policy fits this scenario; pass --planner to choose)"), file=sys.stderr)
    from planner.policy.files import file_history, served_line

    history = None
    if planner in LEARNED:  # what the planner's network is: the name alone does not say
        from planner.policy.serving import resolve

        history = file_history(resolve(LEARNED[planner], scenario, args.policy)[0])
        print(f"splitinfer launch: {served_line(planner, history)}", file=sys.stderr)
    conf = LaunchConfig(scenario, planner=planner, policy=args.policy, images_dir=args.images, external=args.external,
                        listen=args.listen, swarm=args.swarm, join_timeout_s=args.join_timeout,
                        slot_timeout_s=args.slot_timeout, secret=key, lease_s=args.lease, faults=faults,
                        backend=args.backend, time_dilation=dilation, hosts=hosts,
                        start_method=args.start_method, uavs_per_process=args.uavs_per_process,
                        router=args.router, hub=args.hub, tls=args.tls)
    from splitinfer.dashboard.option import open_dashboard
    from splitinfer.runtime.hooks import HookFanout

    devices = [k.name for k in scenario.device_kinds()]
    dashboard = open_dashboard(args, "launch", f"splitinfer launch: {scenario.net}, {scenario.uavs} UAVs, "
                               f"planner {planner if history is None else served_line(planner, history)}",
                               scenario.uavs, scenario.requests, devices)
    progress = RichProgress(scenario.uavs, scenario.requests, devices)
    hooks = progress if dashboard is None else HookFanout(progress, dashboard.hooks)

    def on_term(*_):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        result = run_launch(conf, hooks)
    except BaseException:
        if dashboard is not None:
            dashboard.stop()
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        progress.close()
    if args.record:
        doc = result.to_json()
        doc["config"]["derived"] = derived(scenario)
        try:
            with open(args.record, "w") as fh:
                json.dump(doc, fh, indent=1)
        except OSError as exc:
            raise UserError(f"cannot write {args.record}: {exc.strerror}") from None
    if args.json:
        print(json.dumps(result.summary, indent=1))
    else:
        print_summary(result)
    if dashboard is not None:
        dashboard.hold(result.summary)  # until Ctrl-C
    return 0 if result.summary["failed"] == 0 else 1


def print_summary(result) -> None:
    from splitinfer.core.report import human_bytes, print_table

    s = result.summary
    sc = result.config["scenario"]
    label = s["clock"]

    def ms(v):
        return "-" if v is None else f"{v * 1e3:.2f} ms"

    def ratio(v):
        return "-" if v is None else f"{v:.3f}"

    rows = [
        ["requests", f"{s['completed']} completed, {s['failed'] - s['lost']} failed, {s['lost']} lost "
                     f"of {s['requests']}"],
        [f"latency p50 ({label})", ms(s["measured_p50_s"])],
        ["latency p50 (predicted)", ms(s["predicted_p50_s"])],
        [f"latency p95 ({label})", ms(s["measured_p95_s"])],
        ["latency p95 (predicted)", ms(s["predicted_p95_s"])],
        [f"{label} p50 / predicted p50", ratio(s["ratio_p50"])],
        [f"{label}/predicted per request: median (fidelity)", ratio(s["median_ratio"])],
        [f"drift ({label} - predicted) p50 / p95", f"{ms(s['drift_p50_s'])} / {ms(s['drift_p95_s'])}"],
        ["shared bytes sent / received", f"{human_bytes(s['shared_bytes_sent'])} / {human_bytes(s['shared_bytes_received'])}"],
        ["shared bytes (predicted)", human_bytes(s["shared_bytes_predicted"])],
        ["logits equal to the unsplit model", f"{s['matches_reference']}/{s['completed']}"],
        ["accuracy (labelled images)", "-" if s["accuracy"] is None else f"{s['accuracy']:.1%}"],
        ["compute overruns (host slower than device)", f"{s['overruns']} layers, {s['overrun_s'] * 1e3:.1f} ms in all"],
        ["late jobs / late transfers", f"{s['late_jobs']} / {s['late_transfers']}"],
        *lag_rows(s),
        *memory_rows(s),
        *_hosts_rows(s.get("hosts") or {}, human_bytes),
        ["wall time (start-up)", f"{s['wall_s']:.1f} s ({s['startup_s']:.1f} s)"],
    ]
    refused = s.get("plans_refused") or {}
    if refused.get("count"):
        rows.append(["plans refused (slots)", f"{refused['count']}: "
                     + ", ".join(f"{kind} {n}" for kind, n in refused["by_kind"].items())])
    for reason, n in s["failure_reasons"].items():
        rows.append([f"failed x{n}", reason])
    f, rec = s.get("faults") or {}, s.get("recovery") or {}
    if f.get("faults"):
        detect = f.get("median_time_to_detect_s")
        rows.append(["faults injected / detected", f"{f['injected']} / {f['detected']}"
                     + ("" if detect is None else f" (median time to detect {detect * 1e3:.0f} ms)")])
        for one in f["faults"]:
            join = "time_to_join_s" in one
            took = one.get("time_to_join_s" if join else "time_to_detect_s")
            missed = one.get("note") or ("never in the roster" if join else "not detected")
            rows.append([f"  {one['fault']}", "not injected" if one["injected_s"] is None else
                         f"at {one['injected_s']:.2f} s, " + (missed if took is None else
                                                             f"{'in the roster' if join else 'detected'} after {took:.3f} s")])
    if rec.get("rerouted") or f.get("faults"):
        rows.append(["requests re-routed / resumed / restarted",
                     f"{rec.get('rerouted', 0)} / {rec.get('resumed', 0)} / {rec.get('restarted', 0)}"])
    if s.get("rejected"):
        rows.append(["samples rejected", ", ".join(f"{k} {v}" for k, v in s["rejected"].items())])
    if s.get("dilation_why"):
        rows.append(["time dilation", s["dilation_why"]])
    title = (f"splitinfer launch: {sc['net']}, {sc['uavs']} UAVs, {sc['grid']['rows']}x{sc['grid']['cols']} grid, "
             f"planner {s['planner']}, preset {sc['preset']}, clock {sc['clock']} (figures {label}); {s['images']}")
    print_table(title, ["", "value"], rows)
    if s.get("policy"):  # what the learned planner's network is: the name alone does not say
        from planner.policy.files import served_line

        print(served_line(s["planner"], s["policy"]))
    for w in s.get("warnings", []):
        print(w)


def lag_rows(s: dict) -> list[list[str]]:
    """What the emulated timeline absorbed, and the coordinator's own stopwatch."""
    lag = s.get("absorbed_lag") or {}
    if not lag.get("hops") or s["clock"] in ("modeled", "native"):
        rows = []
    else:
        def us(v):
            return "-" if v is None else f"{v * 1e3:.3f} ms"

        rows = [["absorbed host lag per hop p50 / p95 / max",
                 f"{us(lag['hop_p50_s'])} / {us(lag['hop_p95_s'])} / {us(lag['hop_max_s'])}"],
                ["absorbed host lag per request p50 / p95",
                 f"{us(lag['request_p50_s'])} / {us(lag['request_p95_s'])} ({lag['share']:.2%} of the time)"]]
    if s.get("e2e_ratio_p50") is not None:
        rows.append(["e2e (coordinator's stopwatch)/predicted p50 / p95",
                     f"{s['e2e_ratio_p50']:.3f} / {s['e2e_ratio_p95']:.3f}"])
    return rows


def memory_rows(s: dict) -> list[list[str]]:
    from splitinfer.core.report import human_bytes

    def b(v):
        return "-" if v is None else human_bytes(v)

    return [[f"UAV {u} memory: m_j sum / real weights / PSS (RSS) / budget",
             f"{b(m.get('weight_bytes'))} / {b(m.get('real_weight_bytes'))} / {b(m.get('pss_bytes'))} "
             f"({b(m.get('rss_bytes'))}) / {b(m.get('budget_bytes'))}"] for u, m in s.get("memory", {}).items()]


def _hosts_rows(h: dict, human_bytes) -> list[list[str]]:
    """Which hosts and radio ran, and what the kernel links really carried."""
    if not h:
        return []
    rows = [["hosts", "local (loopback)" if h["hosts"] == "local" else f"netns, one namespace per UAV ({h['subnet']})"],
            ["radio", h["label"]]]
    if h.get("star"):
        rows.append(["links", "a star: every UAV connects to the hub's Zenoh router alone"])
    if "link_bytes" in h:
        rows.append(["bytes on the UAV-to-UAV kernel links", human_bytes(h["link_bytes"])])
    if "uplink_bytes" in h:
        rows.append(["bytes on the UAVs' kernel links to the hub, up / down",
                     f"{human_bytes(h['uplink_bytes'])} / {human_bytes(h['downlink_bytes'])}"])
    if h.get("loss"):
        rows.append(["packets dropped by the lossy radio", str(h.get("dropped_packets", 0))])
    return rows
