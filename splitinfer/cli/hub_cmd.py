"""``splitinfer hub``: the swarm's Zenoh router, for a star network.

Zenoh peers do not relay, so in a mesh every worker must reach every other. Where UAVs reach
only the ground station, run this there: a Zenoh session in router mode listening on
``--listen``, which relays between the sessions connected to it. The coordinator (``launch
--hub ENDPOINT``) and every worker (``worker --hub ENDPOINT``) connect to it alone, as clients,
and listen nowhere. Every link must present the swarm's link password (derived from the swarm
secret, as in a mesh): a session without it cannot link to the hub, so it can neither publish
nor subscribe. The hub carries no state of its own: restart it and the swarm's sessions link
again. It runs until Ctrl-C or SIGTERM.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default="tcp/0.0.0.0:7447", metavar="ENDPOINT",
                        help="where the coordinator and the workers connect")
    parser.add_argument("--secret-file", metavar="FILE",
                        help="the swarm secret (default: $SPLITINFER_SECRET); the coordinator's, never on a command line")
    parser.add_argument("--lease", type=float, default=2.0, metavar="S",
                        help="link lease: a frozen member is dropped within about this long")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from devices.zconf import check_endpoint, error_line, open_session
    from splitinfer.core import secret
    from splitinfer.core.errors import UserError

    check_endpoint(args.listen)
    if not 0.1 <= args.lease <= 60:
        raise UserError(f"--lease must be between 0.1 and 60 s, got {args.lease}")
    key = secret.resolve(args.secret_file, generate=False)
    zenoh.init_log_from_env_or("error")
    try:
        session = open_session([args.listen], secret=key, lease_s=args.lease, mode="router")
    except zenoh.ZError as exc:
        raise UserError(f"cannot listen on {args.listen}: {error_line(exc)}") from None
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(f"splitinfer hub: Zenoh router on {args.listen}; start the coordinator and the workers with "
              f"--hub {args.listen.replace('0.0.0.0', 'THIS_HOST')} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
    print("splitinfer hub: stopped", file=sys.stderr)
    return 0
