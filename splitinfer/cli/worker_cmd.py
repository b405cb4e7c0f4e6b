"""``splitinfer worker``: one emulated UAV, or a group of them in one process, that joins a swarm over Zenoh.

``launch`` starts its workers with this very command; on another machine, run it by hand with
``--connect tcp/COORDINATOR_HOST:PORT --listen tcp/THIS_HOST_IP:0`` (a mesh: every UAV reaches
every other), or with ``--hub tcp/HUB_HOST:PORT`` alone where UAVs reach only the ground station
(a star through ``splitinfer hub`` or ``launch --router``; see README, multi-host).
"""
from __future__ import annotations

import argparse
import os
import sys

from devices.worker_env import LOGDIR_ENV, MALLOC_ENV, PARENT_ENV


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from splitinfer.core.config import DEVICE_KINDS

    parser.add_argument("--uav-id", type=int, action="append", required=True,
                        help="this UAV's id in the swarm (0 .. N-1); repeat to host several UAVs in this process")
    parser.add_argument("--device", action="append", required=True, metavar="KIND|FILE.toml",
                        help=f"emulated device kind ({', '.join(DEVICE_KINDS)}) or a kind file "
                             "(splitinfer calibrate --device-file FILE.toml): one for every --uav-id, "
                             "or one per --uav-id")
    reach = parser.add_mutually_exclusive_group(required=True)
    reach.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="the coordinator's hub, e.g. tcp/10.0.0.5:7447 (repeatable); this worker listens too "
                            "and every other UAV must reach it")
    reach.add_argument("--hub", metavar="ENDPOINT",
                       help="the swarm's Zenoh router (splitinfer hub, or launch --router), e.g. tcp/10.0.0.5:7447: "
                            "this worker connects to it alone and listens nowhere")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="where other UAVs reach this one (default tcp/127.0.0.1:0; "
                             "across hosts give this host's address, e.g. tcp/10.0.0.7:0)")
    parser.add_argument("--swarm", default="swarm", help="swarm name; must match the coordinator's")
    parser.add_argument("--memory-mib", type=float, action="append", metavar="MIB",
                        help="weight-memory budget in MiB (default: the device kind's); one for all, or one per --uav-id")
    parser.add_argument("--join-timeout", type=float, default=60.0, metavar="S",
                        help="seconds to wait for the coordinator")
    parser.add_argument("--verbose", action="store_true", help="say why the worker stops")
    parser.add_argument("--no-shared-memory", action="store_true",
                        help="keep every payload on the TCP link (Zenoh otherwise uses /dev/shm on one host)")
    parser.add_argument("--credential", metavar="FILE",
                        help="this worker's own credential, made by splitinfer credential --uav I "
                             "(default: $SPLITINFER_CREDENTIAL); never on a command line")
    parser.add_argument("--secret-file", metavar="FILE",
                        help="the swarm's master secret instead of a credential (default: $SPLITINFER_SECRET): "
                             "this host could then act as any member")
    parser.add_argument("--tls", action="store_true",
                        help="mutual TLS on every link with the credential's certificate "
                             "(splitinfer credential --tls); tcp/ endpoints are used as tls/")
    parser.add_argument("--lease", type=float, default=2.0, metavar="S",
                        help="link lease: a frozen peer is dropped within about this long")


def run(args: argparse.Namespace) -> int:
    started_as_command = sys.argv[1:2] == ["worker"]  # not when called in-process
    parent = os.environ.get(PARENT_ENV, "")
    if started_as_command and parent.isdigit():
        # first of all, before torch: a launch killed while this worker starts leaves no orphan
        from devices import parentwatch

        parentwatch.start(int(parent), os.environ.get(LOGDIR_ENV))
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
    """The worker group's settings from its flags, checked (one-line errors)."""
    from devices.workerconf import UavSpec, WorkerConfig
    from devices.zconf import check_endpoint, tls_endpoint
    from splitinfer.core import credential
    from splitinfer.core.config.kinds import resolve_kind
    from splitinfer.core.errors import UserError

    ids = args.uav_id
    bad = [i for i in ids if i < 0]
    if bad:
        raise UserError(f"--uav-id must be >= 0, got {bad[0]}")
    if len(set(ids)) != len(ids):
        raise UserError(f"--uav-id given twice: {sorted(i for i in set(ids) if ids.count(i) > 1)}")
    devices = _per_uav("--device", args.device, len(ids))
    for d in set(devices):
        resolve_kind(d)  # an unknown kind or a bad kind file fails here, in one line
    memory = _per_uav("--memory-mib", args.memory_mib or [None], len(ids))
    if any(m is not None and m < 0 for m in memory):
        raise UserError("--memory-mib must be >= 0")
    if not 0.1 <= args.lease <= 60:
        raise UserError(f"--lease must be between 0.1 and 60 s, got {args.lease}")
    if args.hub and args.listen:
        raise UserError("--listen is for a mesh (--connect): a worker behind --hub listens nowhere")
    connect = tuple(check_endpoint(e) for e in ([args.hub] if args.hub else args.connect))
    listen = () if args.hub else tuple(check_endpoint(e) for e in (args.listen or ["tcp/127.0.0.1:0"]))
    cred = credential.resolve(args.credential, ids, args.secret_file)
    if args.tls != (cred.tls is not None):
        raise UserError("--tls needs a credential with a certificate (splitinfer credential --tls)" if args.tls else
                        "this credential holds a certificate: add --tls (its links are mutual TLS)")
    if args.tls:
        connect, listen = tuple(map(tls_endpoint, connect)), tuple(map(tls_endpoint, listen))
    parent = os.environ.get(PARENT_ENV)
    uavs = tuple(UavSpec(i, d, None if m is None else int(m * (1 << 20))) for i, d, m in zip(ids, devices, memory))
    return WorkerConfig(uavs, connect, listen, args.swarm, args.join_timeout, args.verbose,
                        shared_memory=not args.no_shared_memory,
                        credential=cred, lease_s=args.lease, grace_s=max(5.0, 3 * args.lease),
                        parent_pid=int(parent) if parent and parent.isdigit() else None,
                        log_dir=os.environ.get(LOGDIR_ENV), mode="client" if args.hub else "peer")


def _per_uav(flag: str, values: list, n: int) -> list:
    """One value for every UAV, or one per UAV in order."""
    from splitinfer.core.errors import UserError

    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise UserError(f"give {flag} once, or once per --uav-id ({n}), not {len(values)} times")
    return values
