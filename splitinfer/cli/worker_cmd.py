"""``splitinfer worker``: one emulated UAV that joins a swarm over Zenoh.

``launch`` starts its workers with this very command; on another machine, run it by hand with
``--connect tcp/COORDINATOR_HOST:PORT --listen tcp/THIS_HOST_IP:0`` (see README, multi-host).
"""
from __future__ import annotations

import argparse
import os
import sys

from splitinfer.runtime.worker_env import MALLOC_ENV  # glibc malloc settings (DESIGN.md §4)

#: set by ``launch`` for the workers it starts: they exit as soon as that process is gone
PARENT_ENV = "SPLITINFER_PARENT"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from splitinfer.config import DEVICE_KINDS

    parser.add_argument("--uav-id", type=int, required=True, help="this UAV's id in the swarm (0 .. N-1)")
    parser.add_argument("--device", required=True, metavar="KIND|FILE.toml",
                        help=f"emulated device kind ({', '.join(DEVICE_KINDS)}) or a kind file "
                             "(splitinfer calibrate --out FILE.toml)")
    parser.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                        help="the coordinator's hub, e.g. tcp/10.0.0.5:7447 (repeatable)")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="where other UAVs reach this one (default tcp/127.0.0.1:0; "
                             "across hosts give this host's address, e.g. tcp/10.0.0.7:0)")
    parser.add_argument("--swarm", default="swarm", help="swarm name; must match the coordinator's")
    parser.add_argument("--memory-mib", type=float, metavar="MIB",
                        help="weight-memory budget in MiB (default: the device kind's)")
    parser.add_argument("--join-timeout", type=float, default=60.0, metavar="S",
                        help="seconds to wait for the coordinator")
    parser.add_argument("--verbose", action="store_true", help="say why the worker stops")
    parser.add_argument("--no-shared-memory", action="store_true",
                        help="keep every payload on the TCP link (Zenoh otherwise uses /dev/shm on one host)")
    parser.add_argument("--secret-file", metavar="FILE",
                        help="the swarm secret (default: $SPLITINFER_SECRET); the coordinator's, never on a command line")
    parser.add_argument("--lease", type=float, default=2.0, metavar="S",
                        help="link lease: a frozen peer is dropped within about this long")


def run(args: argparse.Namespace) -> int:
    started_as_command = sys.argv[1:2] == ["worker"]  # not when called in-process
    if started_as_command and any(os.environ.get(k) != v for k, v in MALLOC_ENV.items()):
        # malloc reads these at process start only: start again with them set
        env = {**os.environ, **MALLOC_ENV}
        os.execve(sys.executable, [sys.executable, "-m", "splitinfer", *sys.argv[1:]], env)
    from devices.worker import main

    conf = config_from_args(args)
    rc = main(conf)  # the Zenoh session is closed by now
    if started_as_command:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)  # skip tearing down torch's modules: seconds, for nothing left to clean
    return rc


def config_from_args(args: argparse.Namespace):
    """The worker's settings from its flags, checked (one-line errors)."""
    from devices.worker import WorkerConfig
    from devices.zconf import check_endpoint
    from splitinfer import secret
    from splitinfer.config.kinds import resolve_kind
    from splitinfer.errors import UserError

    if args.uav_id < 0:
        raise UserError(f"--uav-id must be >= 0, got {args.uav_id}")
    resolve_kind(args.device)  # an unknown kind or a bad kind file fails here, in one line
    if args.memory_mib is not None and args.memory_mib < 0:
        raise UserError("--memory-mib must be >= 0")
    if not 0.1 <= args.lease <= 60:
        raise UserError(f"--lease must be between 0.1 and 60 s, got {args.lease}")
    connect = tuple(check_endpoint(e) for e in args.connect)
    listen = tuple(check_endpoint(e) for e in (args.listen or ["tcp/127.0.0.1:0"]))
    key = secret.resolve(args.secret_file, generate=False)
    parent = os.environ.get(PARENT_ENV)
    return WorkerConfig(args.uav_id, args.device, connect, listen, args.swarm,
                        None if args.memory_mib is None else int(args.memory_mib * (1 << 20)),
                        args.join_timeout, args.verbose, shared_memory=not args.no_shared_memory,
                        secret=key, lease_s=args.lease, grace_s=max(5.0, 3 * args.lease),
                        parent_pid=int(parent) if parent and parent.isdigit() else None,
                        log_dir=os.environ.get("SPLITINFER_LOGDIR"))
