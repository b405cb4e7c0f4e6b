"""``splitinfer credential``: one UAV's own credential, for a worker on another host.

On the coordinator's host, with the swarm's master secret::

    splitinfer credential --uav 2 --secret-file swarm.secret --credential-file uav2.key
    splitinfer credential --uav 2 --tls --uavs 5 --secret-file swarm.secret > uav2.key   # for --tls

Copy ``uav2.key`` to the board (readable by the worker's user only) and run ``splitinfer worker
--uav-id 2 --credential uav2.key ...`` there (with ``--tls`` if it holds a certificate). It holds
UAV 2's key, the swarm's link password and, with ``--tls``, a certificate naming UAV 2 from the
CA the coordinator derives from the same secret: that board can speak as UAV 2 and nobody else.
"""
from __future__ import annotations

import argparse
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--uav", type=int, action="append", required=True, metavar="I",
                        help="the UAV the credential is for (repeat for a worker hosting several, not with --tls)")
    parser.add_argument("--secret-file", metavar="FILE",
                        help="the swarm's master secret (default: $SPLITINFER_SECRET); the coordinator's")
    parser.add_argument("--tls", action="store_true",
                        help="add a certificate for the UAV, for a swarm launched with --tls")
    parser.add_argument("--uavs", type=int, metavar="N",
                        help="with --tls: the swarm's size, which the worker's access-control rules name")
    parser.add_argument("--credential-file", metavar="FILE",
                        help="write it to FILE (created readable by this user only) instead of stdout")


def run(args: argparse.Namespace) -> int:
    from splitinfer.core import secret
    from splitinfer.core.credential import issue
    from splitinfer.core.errors import UserError

    if any(u < 0 for u in args.uav):
        raise UserError("--uav must be >= 0")
    if args.tls and (args.uavs is None or args.uavs < 1):
        raise UserError("--tls needs --uavs N, the swarm's size")
    if args.tls and any(u >= args.uavs for u in args.uav):
        raise UserError(f"--uav must be below --uavs {args.uavs}")
    if not args.tls and args.uavs is not None:
        raise UserError("--uavs is for --tls")
    master = secret.resolve(args.secret_file, generate=False)
    authority = None
    if args.tls:
        from splitinfer.core.pki import Authority

        authority = Authority(master)
    text = issue(master, args.uav, authority, args.uavs).to_text() + "\n"
    if args.credential_file:
        try:
            fd = os.open(args.credential_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        except OSError as exc:
            raise UserError(f"cannot write --credential-file {args.credential_file}: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0
