"""Kernel-shaped radio links between UAV namespaces: htb per destination, netem for loss/jitter.

On each UAV's ``eth0`` (inside its namespace) the root qdisc is htb. Class ``1:1`` (the
default) carries the control plane to the coordinator, unshaped. Every other UAV k has a class
``1:(0x100+k)``, selected by a u32 filter on k's address; under ``--radio tc`` its rate (and
ceiling: no borrowing) is rho_ik from :func:`splitinfer.channel.rate_table_bps` for the two
UAVs' cells, changed at every slot, with a burst of a few packets so a frame cannot jump the
rate; under ``--radio app`` the class is unlimited and the worker paces its own chunks. With
``--loss P`` or ``--jitter MS`` each per-destination class gets a netem child (loss P, delay
uniform in 0..MS), so the lossy radio is the UAV-to-UAV links, never the coordinator's.
The per-class byte counters say how many bytes really crossed each link.
"""
from __future__ import annotations

import json
import math
from typing import Mapping

from splitinfer.runtime.netns import Namespaces, run_cmd

DEV = "eth0"
#: The unshaped rate: the control plane, and every link under --radio app.
UNLIMITED = "10gbit"
#: Smallest burst htb gets: one full Ethernet frame. A frame can jump the rate by at most this
#: (measured: 12 kB at 1 Mbit/s arrived at 0.93 x 8K/rho; with a 100-byte burst a 12 kB frame at
#: 80 Mbit/s once took 13 x its airtime).
MIN_BURST = 1514
#: At high rates the burst may hold this much airtime (timer slack), never more.
BURST_S = 0.0002


def classid(dest: int) -> str:
    return f"1:{0x100 + dest:x}"


def _burst(rate_bps: float) -> int:
    return max(MIN_BURST, int(math.ceil(rate_bps / 8 * BURST_S)))


def _rate_spec(rate_bps: float | None) -> str:
    if rate_bps is None:
        return f"rate {UNLIMITED} quantum 60000"
    r = max(int(rate_bps), 8)
    b = _burst(r)
    return f"rate {r}bit ceil {r}bit burst {b} cburst {b} quantum 1514"


def netem_spec(loss: float, jitter_ms: float) -> str:
    parts = []
    if loss > 0:
        parts.append(f"loss {loss * 100:g}%")
    if jitter_ms > 0:
        half = jitter_ms / 2  # delay uniform in [half - half, half + half] = [0, jitter]
        parts.append(f"delay {half * 1000:.0f}us {half * 1000:.0f}us")
    return " ".join(parts)


class LinkShaper:
    """The qdiscs, classes and filters on every UAV namespace's link; rates per slot."""

    def __init__(self, spaces: Namespaces, kernel_rates: bool, loss: float = 0.0, jitter_ms: float = 0.0) -> None:
        self.spaces = spaces
        self.kernel_rates = kernel_rates
        self.loss = loss
        self.jitter_ms = jitter_ms
        self.rates: dict[tuple[int, int], float] = {}
        self.changes = 0

    def _batch(self, uav: int, lines: list[str]) -> None:
        if lines:
            run_cmd(["tc", "-n", self.spaces.ns(uav), "-batch", "-"], stdin="\n".join(lines) + "\n")

    def install(self) -> None:
        n = self.spaces.n_uavs
        netem = netem_spec(self.loss, self.jitter_ms)
        for i in range(n):
            lines = [f"qdisc add dev {DEV} root handle 1: htb default 1",
                     f"class add dev {DEV} parent 1: classid 1:1 htb {_rate_spec(None)}"]
            for k in range(n):
                if k == i:
                    continue
                cls = classid(k)
                lines.append(f"class add dev {DEV} parent 1: classid {cls} htb {_rate_spec(None)}")
                if netem:
                    lines.append(f"qdisc add dev {DEV} parent {cls} handle {0x100 + k:x}: netem {netem}")
                lines.append(f"filter add dev {DEV} parent 1: protocol ip prio 1 u32 match ip dst "
                             f"{self.spaces.address(k)}/32 flowid {cls}")
            self._batch(i, lines)

    def set_rates(self, rates: Mapping[tuple[int, int], float]) -> None:
        """Under kernel shaping, each link's class to its rho_ik this slot (changed links only)."""
        if not self.kernel_rates:
            return
        per_uav: dict[int, list[str]] = {}
        for (i, k), r in rates.items():
            if self.rates.get((i, k)) == r:
                continue
            per_uav.setdefault(i, []).append(f"class change dev {DEV} parent 1: classid {classid(k)} htb {_rate_spec(r)}")
            self.rates[(i, k)] = r
        for i, lines in per_uav.items():
            self._batch(i, lines)
            self.changes += len(lines)

    def link_bytes(self) -> dict[tuple[int, int], int]:
        """Bytes each UAV-to-UAV link really carried (the htb class counters, headers included)."""
        out = {}
        for i in range(self.spaces.n_uavs):
            proc = run_cmd(["tc", "-n", self.spaces.ns(i), "-s", "-j", "class", "show", "dev", DEV], check=False)
            try:
                classes = json.loads(proc.stdout or "[]")
            except ValueError:
                continue
            for c in classes:
                handle = c.get("handle", "")
                major, _, minor = handle.partition(":")
                if major == "1" and minor and int(minor, 16) >= 0x100:
                    out[(i, int(minor, 16) - 0x100)] = int(c.get("stats", {}).get("bytes", 0))
        return out

    def qdiscs(self, uav: int) -> str:
        return run_cmd(["tc", "-n", self.spaces.ns(uav), "qdisc", "show", "dev", DEV], check=False).stdout
