"""Kernel-shaped radio links between UAV namespaces: htb per destination, random loss, jitter.

Sending side, on each UAV's ``eth0`` (inside its namespace): the root qdisc is htb. Class ``1:1``
(the default) carries the control plane to the coordinator, unshaped. Every other UAV k has a
class ``1:(0x100+k)``, selected by a u32 filter on k's address; under ``--radio tc`` its rate (and
ceiling: no borrowing) is rho_ik from :func:`splitinfer.core.channel.rate_table_bps` for the two
UAVs' cells, changed at every slot, with a burst of one packet so a frame cannot jump the rate;
under ``--radio app`` the class is unlimited and the worker paces its own chunks. The classes'
byte counters say how many bytes really crossed each link.

Receiving side, on the bridge's port toward each UAV (the host end of its veth), only where
``--loss`` or ``--jitter`` asks: from the first slot on (the swarm forms on clean links),
packets from other UAVs (never the coordinator's) are dropped with probability P by a
classic-BPF classifier (``ld rand``) that sends them to a class whose pfifo holds nothing, and, with ``--jitter MS``, delayed uniformly in 0..MS by a netem leaf. The
loss sits on the receiving side on purpose: a packet dropped by the sender's own qdisc is
reported to its TCP at once and resent without any loss recovery, which is not a lossy radio.
The kernel here has no netem (CONFIG_NET_SCH_NETEM unset), so the loss is built from htb, u32,
cls_bpf and pfifo, which it has; ``--jitter`` needs netem and says so in one line where it is
missing.
"""
from __future__ import annotations

import ipaddress
import math
import re
from typing import Mapping

from splitinfer.runtime.netns import Namespaces, NetnsError, run_cmd

DEV = "eth0"
#: The unshaped rate: the control plane, and every link under --radio app.
UNLIMITED = "10gbit"
#: Smallest burst htb gets: one full Ethernet frame. A frame can jump the rate by at most this
#: (measured: 12 kB at 1 Mbit/s arrived at 0.93 x 8K/rho; with a 100-byte burst a 12 kB frame at
#: 80 Mbit/s once took 13 x its airtime).
MIN_BURST = 1514
#: At high rates the burst may hold this much airtime (timer slack), never more.
BURST_S = 0.0002
#: Classes on the bridge's port toward a UAV: control (default), other UAVs' traffic, dropped.
PORT_CONTROL, PORT_UAVS, PORT_DROP = "1:1", "1:2", "1:3"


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


def loss_bytecode(loss: float, spared_src: str) -> str:
    """Classic BPF for ``tc filter ... bpf bytecode``: match (-1) a packet whose IPv4 source is
    not ``spared_src`` with probability ``loss``; no match (0) otherwise. Offsets are from the
    Ethernet header (egress)."""
    spared = int(ipaddress.IPv4Address(spared_src))
    keep = min(int(round((1.0 - loss) * 2**32)), 2**32 - 1)  # rand >= keep happens with probability ~loss
    prog = [(0x20, 0, 0, 26),            # A = IPv4 source address
            (0x15, 3, 0, spared),        # the coordinator's: never dropped
            (0x20, 0, 0, 0xFFFFF038),    # A = a random u32 (SKF_AD_OFF + SKF_AD_RANDOM)
            (0x35, 0, 1, keep),          # A >= keep ?
            (0x06, 0, 0, 0xFFFFFFFF),    # yes: match, to the filter's class
            (0x06, 0, 0, 0)]             # no: not this filter's
    return ",".join([str(len(prog)), *(f"{c} {jt} {jf} {k}" for c, jt, jf, k in prog)])


def jitter_spec(jitter_ms: float) -> str:
    half_us = jitter_ms * 1000 / 2  # delay uniform in [half - half, half + half] = [0, jitter]
    return f"delay {half_us:.0f}us {half_us:.0f}us"


class LinkShaper:
    """The qdiscs, classes and filters on every UAV's link; rates per slot; what they counted."""

    def __init__(self, spaces: Namespaces, kernel_rates: bool, loss: float = 0.0, jitter_ms: float = 0.0) -> None:
        self.spaces = spaces
        self.kernel_rates = kernel_rates
        self.loss = loss
        self.jitter_ms = jitter_ms
        self.rates: dict[tuple[int, int], float] = {}
        self.changes = 0
        self.losing = False

    def _batch(self, uav: int | None, lines: list[str]) -> None:
        """One ``tc -batch``: inside UAV ``uav``'s namespace, or in the host's (None)."""
        if lines:
            where = ["-n", self.spaces.ns(uav)] if uav is not None else []
            run_cmd(["tc", *where, "-batch", "-"], stdin="\n".join(lines) + "\n")

    def install(self) -> None:
        n = self.spaces.n_uavs
        for i in range(n):
            lines = [f"qdisc add dev {DEV} root handle 1: htb default 1",
                     f"class add dev {DEV} parent 1: classid 1:1 htb {_rate_spec(None)}"]
            for k in range(n):
                if k != i:
                    lines += [f"class add dev {DEV} parent 1: classid {classid(k)} htb {_rate_spec(None)}",
                              f"filter add dev {DEV} parent 1: protocol ip prio 1 u32 match ip dst "
                              f"{self.spaces.address(k)}/32 flowid {classid(k)}"]
            self._batch(i, lines)
        if self.loss or self.jitter_ms:
            for k in range(n):
                self._impair_port(k)

    def _impair_port(self, uav: int) -> None:
        dev, hub = self.spaces.host_link(uav), self.spaces.hub_address
        lines = [f"qdisc add dev {dev} root handle 1: htb default 1",
                 f"class add dev {dev} parent 1: classid {PORT_CONTROL} htb {_rate_spec(None)}",
                 f"class add dev {dev} parent 1: classid {PORT_UAVS} htb {_rate_spec(None)}",
                 f"filter add dev {dev} parent 1: protocol ip prio 2 u32 match ip src {hub}/32 flowid {PORT_CONTROL}",
                 f"filter add dev {dev} parent 1: protocol ip prio 3 u32 match ip src {self.spaces.subnet} "
                 f"flowid {PORT_UAVS}"]
        if self.loss:  # the class that drops; its filter comes with the first slot (start_loss)
            lines += [f"class add dev {dev} parent 1: classid {PORT_DROP} htb {_rate_spec(None)}",
                      f"qdisc add dev {dev} parent {PORT_DROP} handle 3: pfifo limit 0"]  # holds nothing: drops
        if self.jitter_ms:
            lines.append(f"qdisc add dev {dev} parent {PORT_UAVS} handle 2: netem {jitter_spec(self.jitter_ms)}")
        try:
            self._batch(None, lines)
        except NetnsError as exc:
            if self.jitter_ms and "unknown" in str(exc).lower():
                raise NetnsError("--jitter needs the kernel's netem qdisc, which this kernel lacks "
                                 "(CONFIG_NET_SCH_NETEM); --loss works without it") from None
            raise

    def start_loss(self) -> None:
        """From now on, drop packets between UAVs (called at the first slot: the swarm forms on
        clean links, the mission flies on lossy ones). Idempotent."""
        if not self.loss or self.losing:
            return
        hub = self.spaces.hub_address
        for k in range(self.spaces.n_uavs):
            self._batch(None, [f"filter add dev {self.spaces.host_link(k)} parent 1: protocol ip prio 1 bpf bytecode "
                               f'"{loss_bytecode(self.loss, hub)}" flowid {PORT_DROP}'])
        self.losing = True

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

    @staticmethod
    def _class_stats(args: list[str]) -> dict[str, tuple[int, int]]:
        """htb class -> (bytes sent, packets dropped); tc 6.1 prints no JSON for htb classes."""
        text = run_cmd(args, check=False).stdout
        return {c: (int(b), int(d)) for c, b, d in
                re.findall(r"^class htb (\S+) .*\n\s+Sent (\d+) bytes \d+ pkt \(dropped (\d+)", text, re.M)}

    def link_bytes(self) -> dict[tuple[int, int], int]:
        """Bytes each UAV-to-UAV link really carried (the senders' htb classes, headers included)."""
        out = {}
        for i in range(self.spaces.n_uavs):
            stats = self._class_stats(["tc", "-n", self.spaces.ns(i), "-s", "class", "show", "dev", DEV])
            for k in range(self.spaces.n_uavs):
                if k != i and classid(k) in stats:
                    out[(i, k)] = stats[classid(k)][0]
        return out

    def dropped_packets(self) -> int:
        """Packets the lossy radio dropped on their way into a UAV (0 without --loss)."""
        if not self.loss:
            return 0
        return sum(self._class_stats(["tc", "-s", "class", "show", "dev", self.spaces.host_link(k)])
                   .get(PORT_DROP, (0, 0))[1] for k in range(self.spaces.n_uavs))
