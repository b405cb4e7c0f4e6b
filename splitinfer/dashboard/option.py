"""``--dashboard [ADDR]`` for ``launch`` and ``bench``: the option, its address, and the page's life
around a run (served from before the swarm starts; after the run, held until Ctrl-C)."""
from __future__ import annotations

import argparse
import signal
import sys

from splitinfer.core.errors import UserError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


def add_dashboard_option(group) -> None:
    group.add_argument("--dashboard", nargs="?", const=f"{DEFAULT_HOST}:{DEFAULT_PORT}", metavar="ADDR",
                       help=f"serve a live page of the swarm at ADDR (HOST:PORT or PORT; bare: "
                            f"{DEFAULT_HOST}:{DEFAULT_PORT}; port 0: a free one) while the run lasts, and its final "
                            "state after it until Ctrl-C (pip install 'splitinfer[dashboard]')")


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``[IPv6]:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1) -> (host, port)."""
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = "", text.strip()
    host = host.strip("[]") or DEFAULT_HOST
    try:
        n = int(port)
    except ValueError:
        n = -1
    if not 0 <= n <= 65535:
        raise UserError(f"--dashboard takes HOST:PORT or PORT (0-65535), got {text!r}")
    return host, n


class Dashboard:
    """The page of one run: its hooks (give them to the coordinator) and its server."""

    def __init__(self, command: str, addr: str, title: str, n_uavs: int, n_requests: int,
                 devices: list[str]) -> None:
        from splitinfer.dashboard.feed import DashboardHooks, EventFeed
        from splitinfer.dashboard.server import DashboardServer

        host, port = parse_address(addr)
        self.command = command
        self.feed = EventFeed()
        self.server = DashboardServer(self.feed, host, port)
        self.url = self.server.start()
        self.hooks = DashboardHooks(self.feed, n_uavs, n_requests, devices, title)
        print(f"splitinfer {command}: dashboard at {self.url}", file=sys.stderr, flush=True)

    def hold(self, summary: dict | None = None) -> None:
        """The run is over: keep its final state served until Ctrl-C (or SIGTERM), then stop."""
        self.hooks.finished(summary)
        sys.stdout.flush()
        print(f"splitinfer {self.command}: run finished; its final state stays at {self.url} "
              "(waiting: Ctrl-C to exit)", file=sys.stderr, flush=True)

        def interrupt(*_):
            raise KeyboardInterrupt

        previous = {s: signal.signal(s, h) for s, h in ((signal.SIGINT, signal.default_int_handler),
                                                        (signal.SIGTERM, interrupt))}
        try:
            while True:
                signal.pause()
        except KeyboardInterrupt:
            pass
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            self.stop()

    def stop(self) -> None:
        self.server.stop()


def open_dashboard(args: argparse.Namespace, command: str, title: str, n_uavs: int, n_requests: int,
                   devices: list[str]) -> Dashboard | None:
    """The run's dashboard when ``--dashboard`` was given, else None."""
    addr = getattr(args, "dashboard", None)
    return None if addr is None else Dashboard(command, addr, title, n_uavs, n_requests, devices)
