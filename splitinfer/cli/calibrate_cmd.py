"""``splitinfer calibrate``: measure this host and write it as a device kind the planner can use.

    splitinfer calibrate --name laptop --device-file laptop.toml   # nets, transport to a local peer
    splitinfer calibrate --echo --listen tcp/0.0.0.0:7450          # on another host: the echo peer
    splitinfer calibrate --peer tcp/10.0.0.7:7450 --device-file pi.toml   # transport to that host
    splitinfer launch --devices laptop.toml ...                     # plan for the measured host
"""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--name", help="device kind name (default: calibrated-HOSTNAME)")
    parser.add_argument("--nets", default="lenet,alexnet",
                        help="nets whose layers are timed, comma-separated (vgg16 takes a minute here)")
    parser.add_argument("--passes", type=int, default=5, help="timed passes per layer, at least")
    parser.add_argument("--memory-mib", type=float, help="weight-memory budget (default: half of MemAvailable)")
    parser.add_argument("--peer", metavar="ENDPOINT",
                        help="a 'splitinfer calibrate --echo' peer to measure the transport to "
                             "(default: one started on this host)")
    parser.add_argument("--no-transport", action="store_true", help="skip the transport measurement")
    parser.add_argument("--echo", action="store_true", help="serve as the echo peer until interrupted")
    parser.add_argument("--listen", metavar="ENDPOINT", help="where --echo listens (e.g. tcp/0.0.0.0:7450)")
    parser.add_argument("--device-file", metavar="FILE.toml",
                        help="write the device kind here, for --devices FILE.toml (default: print it)")
    from splitinfer.cli.options import OUT_IS_A_FOLDER, add_renamed

    add_renamed(parser, "--out", "--device-file", "device_file", OUT_IS_A_FOLDER, metavar="FILE.toml")


def run(args: argparse.Namespace) -> int:
    from splitinfer.cli.options import writable_path
    from splitinfer.core.errors import UserError
    from splitinfer.core.netnames import NET_NAMES

    if args.echo:
        if not args.listen:
            raise UserError("--echo needs --listen ENDPOINT")
        from devices.zconf import check_endpoint
        from splitinfer.calibrate import serve_echo

        check_endpoint(args.listen)
        print(f"splitinfer calibrate: echo peer on {args.listen} (Ctrl-C to stop)", file=sys.stderr)
        serve_echo(args.listen)
        return 0
    nets = [n.strip() for n in args.nets.split(",") if n.strip()]
    unknown = [n for n in nets if n not in NET_NAMES]
    if unknown or not nets:
        raise UserError(f"unknown net {unknown[0] if unknown else ''!r}; choose from {', '.join(NET_NAMES)}")
    if args.passes < 1:
        raise UserError("--passes must be at least 1")
    if args.memory_mib is not None and not args.memory_mib > 0:
        raise UserError("--memory-mib must be positive")
    if args.peer:
        from devices.zconf import check_endpoint

        check_endpoint(args.peer)
    writable_path(args.device_file, "--device-file")
    import os

    name = args.name or f"calibrated-{os.uname().nodename}"
    if not name.replace("-", "").replace("_", "").isalnum():
        raise UserError(f"--name may hold letters, digits, '-' and '_', got {name!r}")
    from splitinfer.calibrate import default_memory_bytes, fit_rate, kind_toml, time_layers

    layers = []
    for net in nets:
        print(f"splitinfer calibrate: timing {net}'s layers", file=sys.stderr, flush=True)
        layers += time_layers(net, args.passes)
    rate = fit_rate(layers)
    memory = int(args.memory_mib * (1 << 20)) if args.memory_mib else default_memory_bytes()
    transport = None if args.no_transport else _transport(args.peer)
    print_fit(name, rate, memory, layers, transport)
    text = kind_toml(name, rate, memory, layers, transport)
    if args.device_file:
        try:
            with open(args.device_file, "w") as fh:
                fh.write(text)
        except OSError as exc:
            raise UserError(f"cannot write {args.device_file}: {exc.strerror}") from None
        print(f"splitinfer calibrate: wrote {args.device_file}; use it with --devices {args.device_file}",
              file=sys.stderr)
    else:
        print(text, end="")
    return 0


def _transport(peer: str | None):
    """Measure to ``peer``, or to an echo peer started here in its own process."""
    from splitinfer.calibrate import probe_transport

    print("splitinfer calibrate: measuring the transport", file=sys.stderr, flush=True)
    if peer:
        return probe_transport(peer)
    import os
    import subprocess

    from devices.zconf import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "calibrate", "--echo", "--listen", endpoint],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ))
    try:
        return probe_transport(endpoint)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def print_fit(name, rate, memory, layers, transport) -> None:
    from splitinfer.core.report import human_bytes, print_table

    rows = [[f"{l.net}:{l.index}", l.name, f"{l.mults:,}", f"{l.seconds * 1e3:.4f}",
             f"{l.mults / rate * 1e3:.4f}", f"{l.error(rate):+.1%}"] for l in layers]
    total_t = sum(l.seconds for l in layers)
    rows.append(["", "total", f"{sum(l.mults for l in layers):,}", f"{total_t * 1e3:.3f}",
                 f"{sum(l.mults for l in layers) / rate * 1e3:.3f}", "+0.0%"])
    print_table(f"{name}: e_i = {rate:.4g} mults/s fitted (sum c_j / sum measured), "
                f"memory budget {human_bytes(memory)}",
                ["layer", "name", "c_j mults", "measured ms", "c_j/e_i ms", "error"], rows)
    if transport is not None:
        print(f"transport to {transport.peer}: {transport.throughput_bps / 1e6:.1f} Mbit/s "
              f"({transport.bulk_bytes / 1e6:.0f} MB), {transport.latency_s * 1e6:.0f} us per message "
              f"one way (p95 {transport.latency_p95_s * 1e6:.0f} us, {transport.pings} round trips)")
