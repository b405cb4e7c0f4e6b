"""Network namespaces as UAV hosts: one namespace per UAV, all on one bridge that the run creates.

Layout, for a run with tag T (the owner's pid in hex, then one hex digit of sequence):

- a bridge ``sinfTb`` in the host namespace with 10.A.B.1/24: the coordinator's hub listens there;
- per UAV i a namespace ``splitinfer-PID-SEQ-uI`` holding ``eth0`` with 10.A.B.(10+i)/24, the
  other end of a veth pair whose host side ``sinfTvI`` is a port of the bridge; ``lo`` up.

A star (``star=True``, for a swarm whose members reach only the hub's router): each UAV's
address is a /32 with one route, to the bridge's address, and every port of the bridge is
isolated, so no UAV namespace can reach another's, on the link or by a route; only the hub.

10.A.B.0/24 is private and chosen not to overlap any address or route of the host; the
namespaces have no default route, so nothing sent in them can leave the run's own links. IPv6
address generation is off on every link the run makes, and GSO is capped at one packet on
``eth0`` so a qdisc there counts real packets (with GSO on, htb let 64 kB super-packets through
and a 1 Mbit/s class carried 1.35 Mbit/s).

Clean-up has one code path, :func:`destroy`, keyed on the tag: kill what still runs inside the
run's namespaces, delete its veths, namespaces and bridge. A small reaper process (``python -m
splitinfer.runtime.netns --reap TAG``, in its own session so Ctrl-C does not reach it) holds a
pipe from the owner and runs :func:`destroy` when that pipe closes: on a normal exit, on an
exception, on Ctrl-C and on SIGKILL of the owner alike. If the reaper is killed too, the next
run's :func:`sweep` removes objects whose owner pid no longer runs, by this module's name
prefixes only.
"""
from __future__ import annotations

import ipaddress
import itertools
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field

from splitinfer.core.errors import UserError

NS_PREFIX = "splitinfer-"
LINK_PREFIX = "sinf"
_NS_RE = re.compile(r"^splitinfer-(\d+)-([0-9a-f])-u(\d+)$")
_LINK_RE = re.compile(r"^sinf([0-9a-f]+)([0-9a-f])(?:b|v\d+)$")
_seq = itertools.count()
#: First host number of a UAV in the run's /24 (.1 is the bridge, the coordinator's side).
FIRST_HOST = 10
MAX_UAVS = 200


class NetnsError(UserError):
    """A namespace, link or qdisc command failed; one line saying which and why."""


def run_cmd(args: list[str], stdin: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """Run one iproute2 command; a failure raises :class:`NetnsError` with the line saying why."""
    proc = subprocess.run(args, input=stdin, capture_output=True, text=True)
    if check and proc.returncode != 0:
        lines = [ln.strip() for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
        why = [ln for ln in lines if ln.startswith(("Error", "RTNETLINK"))] or lines or [f"status {proc.returncode}"]
        raise NetnsError(f"{' '.join(args[:4])} failed: {why[0]}")
    return proc


def check_allowed() -> None:
    """Refuse, in one line, where namespaces cannot be made: not root, or no iproute2."""
    if os.geteuid() != 0:
        raise UserError("--hosts netns needs root (CAP_NET_ADMIN) to create network namespaces; "
                        "run as root or use --hosts local")
    missing = [c for c in ("ip", "tc") if shutil.which(c) is None]
    if missing:
        raise UserError(f"--hosts netns needs iproute2's {' and '.join(missing)} on PATH "
                        "(apt-get install iproute2)")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _names(kind: str) -> list[str]:
    if kind == "netns":
        out = run_cmd(["ip", "netns", "list"], check=False).stdout
        return [line.split()[0] for line in out.splitlines() if line.strip()]
    out = run_cmd(["ip", "-o", "link", "show"], check=False).stdout
    return [m.group(1).split("@")[0] for m in re.finditer(r"^\d+:\s+(\S+):", out, re.M)]


def destroy(tag: str) -> list[str]:
    """Remove every object of run ``tag``: processes inside its namespaces, veths, namespaces,
    bridge. Idempotent; returns the names it removed."""
    pid, seq = int(tag[:-1], 16), tag[-1]
    removed = []
    for ns in _names("netns"):
        m = _NS_RE.match(ns)
        if not m or int(m.group(1)) != pid or m.group(2) != seq:
            continue
        for p in run_cmd(["ip", "netns", "pids", ns], check=False).stdout.split():
            try:
                os.kill(int(p), signal.SIGKILL)  # only ever a process started inside this run's namespace
            except (ProcessLookupError, ValueError):
                pass
    for link in _names("link"):
        if link.startswith(f"{LINK_PREFIX}{tag}v"):
            if run_cmd(["ip", "link", "del", link], check=False).returncode == 0:
                removed.append(link)
    for ns in _names("netns"):
        m = _NS_RE.match(ns)
        if m and int(m.group(1)) == pid and m.group(2) == seq:
            if run_cmd(["ip", "netns", "del", ns], check=False).returncode == 0:
                removed.append(ns)
    bridge = f"{LINK_PREFIX}{tag}b"
    if bridge in _names("link") and run_cmd(["ip", "link", "del", bridge], check=False).returncode == 0:
        removed.append(bridge)
    return removed


def leftovers(tag: str | None = None) -> list[str]:
    """Namespaces and links of this module's naming that still exist (of run ``tag``, or of any)."""
    found = []
    for ns in _names("netns"):
        m = _NS_RE.match(ns)
        if m and (tag is None or (int(m.group(1)) == int(tag[:-1], 16) and m.group(2) == tag[-1])):
            found.append(ns)
    for link in _names("link"):
        m = _LINK_RE.match(link)
        if m and (tag is None or m.group(1) + m.group(2) == tag):
            found.append(link)
    return found


def sweep() -> list[str]:
    """Destroy what runs whose owner process has died left behind (by name prefix only)."""
    tags = set()
    for ns in _names("netns"):
        m = _NS_RE.match(ns)
        if m and not _alive(int(m.group(1))):
            tags.add(f"{int(m.group(1)):x}{m.group(2)}")
    for link in _names("link"):
        m = _LINK_RE.match(link)
        if m and not _alive(int(m.group(1), 16)):
            tags.add(m.group(1) + m.group(2))
    removed = []
    for tag in sorted(tags):
        removed += destroy(tag)
    return removed


def _free_subnet(tag: str) -> ipaddress.IPv4Network:
    """A 10.A.B.0/24 that overlaps no address or route the host already has."""
    used = []
    for args in (["ip", "-j", "-4", "route", "show", "table", "all"], ["ip", "-j", "-4", "addr", "show"]):
        try:
            data = json.loads(run_cmd(args, check=False).stdout or "[]")
        except ValueError:
            data = []
        for item in data:
            if "dst" in item and item["dst"] not in ("default", "0.0.0.0/0"):
                try:
                    used.append(ipaddress.ip_network(item["dst"], strict=False))
                except ValueError:
                    pass
            for a in item.get("addr_info", []):
                used.append(ipaddress.ip_network(f"{a['local']}/{a.get('prefixlen', 32)}", strict=False))
    rng = random.Random(tag)
    for _ in range(500):
        net = ipaddress.ip_network(f"10.{rng.randrange(16, 250)}.{rng.randrange(0, 256)}.0/24")
        if not any(net.overlaps(u) for u in used):
            return net
    raise NetnsError("--hosts netns: no free private 10.x.y.0/24 subnet on this host")


@dataclass
class Namespaces:
    """The run's bridge and one namespace per UAV; :meth:`close` (or the reaper) removes them."""

    n_uavs: int
    star: bool = False  # UAVs reach the bridge's address alone (isolated ports, /32 addresses)
    tag: str = ""
    subnet: ipaddress.IPv4Network | None = None
    names: list[str] = field(default_factory=list)
    _reaper: subprocess.Popen | None = None

    @property
    def bridge(self) -> str:
        return f"{LINK_PREFIX}{self.tag}b"

    @property
    def hub_address(self) -> str:
        return str(self.subnet.network_address + 1)

    def address(self, uav: int) -> str:
        return str(self.subnet.network_address + FIRST_HOST + uav)

    def ns(self, uav: int) -> str:
        return self.names[uav]

    def host_link(self, uav: int) -> str:
        """The bridge's port toward UAV ``uav`` (host side of its veth): what reaches the UAV leaves here."""
        return f"{LINK_PREFIX}{self.tag}v{uav}"

    def prefix(self, uav: int) -> list[str]:
        """The command that runs a program inside UAV ``uav``'s namespace."""
        return ["ip", "netns", "exec", self.names[uav]]

    def open(self) -> "Namespaces":
        check_allowed()
        if not 1 <= self.n_uavs <= MAX_UAVS:
            raise UserError(f"--hosts netns supports 1 to {MAX_UAVS} UAVs, got {self.n_uavs}")
        sweep()
        pid = os.getpid()
        self.tag = f"{pid:x}{next(_seq) % 16:x}"
        self.subnet = _free_subnet(self.tag)
        self.names = [f"{NS_PREFIX}{pid}-{self.tag[-1]}-u{i}" for i in range(self.n_uavs)]
        self._start_reaper()
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def _start_reaper(self) -> None:
        from pathlib import Path

        root = Path(__file__).resolve().parents[2]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])])}
        self._reaper = subprocess.Popen([sys.executable, "-m", "splitinfer.runtime.netns", "--reap", self.tag],
                                        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                        start_new_session=True, env=env, close_fds=True)

    def _create(self) -> None:
        br = self.bridge
        try:
            run_cmd(["ip", "link", "add", br, "type", "bridge", "nf_call_iptables", "0", "nf_call_ip6tables", "0",
                     "nf_call_arptables", "0"])
        except NetnsError as exc:
            raise NetnsError(f"--hosts netns: cannot create a bridge here ({exc})") from None
        run_cmd(["ip", "link", "set", br, "addrgenmode", "none"])
        run_cmd(["ip", "addr", "add", f"{self.hub_address}/{self.subnet.prefixlen}", "dev", br])
        run_cmd(["ip", "link", "set", br, "up"])
        for uav, ns in enumerate(self.names):
            try:
                run_cmd(["ip", "netns", "add", ns])
            except NetnsError as exc:
                raise NetnsError(f"--hosts netns: cannot create a network namespace here ({exc})") from None
            host_end = self.host_link(uav)
            run_cmd(["ip", "link", "add", host_end, "type", "veth", "peer", "name", "eth0", "netns", ns])
            run_cmd(["ip", "link", "set", host_end, "addrgenmode", "none"])
            run_cmd(["ip", "link", "set", host_end, "master", br, "up"])
            if self.star:  # frames from one UAV's port never leave by another UAV's
                run_cmd(["ip", "link", "set", "dev", host_end, "type", "bridge_slave", "isolated", "on"])
            inside = ["ip", "-n", ns]
            run_cmd([*inside, "link", "set", "eth0", "addrgenmode", "none"])
            run_cmd([*inside, "link", "set", "eth0", "gso_max_size", "1500", "gso_max_segs", "1"])
            prefix = 32 if self.star else self.subnet.prefixlen
            run_cmd([*inside, "addr", "add", f"{self.address(uav)}/{prefix}", "dev", "eth0"])
            run_cmd([*inside, "link", "set", "eth0", "up"])
            run_cmd([*inside, "link", "set", "lo", "up"])
            if self.star:  # the one route a UAV has: to the hub
                run_cmd([*inside, "route", "add", f"{self.hub_address}/32", "dev", "eth0"])

    def link_bytes(self, uav: int) -> tuple[int, int]:
        """Bytes UAV ``uav``'s ``eth0`` sent and received (its kernel's counters)."""
        out = run_cmd(["ip", "-n", self.ns(uav), "-j", "-s", "link", "show", "eth0"], check=False).stdout
        try:
            stats = json.loads(out)[0]["stats64"]
            return int(stats["tx"]["bytes"]), int(stats["rx"]["bytes"])
        except (ValueError, LookupError, TypeError):
            return 0, 0

    def close(self) -> None:
        """Remove everything (through the reaper, which also covers a killed owner); wait for it."""
        reaper, self._reaper = self._reaper, None
        if reaper is not None:
            try:
                reaper.stdin.close()
                reaper.wait(timeout=60)
            except (OSError, subprocess.TimeoutExpired):
                reaper.kill()
        if self.tag:
            destroy(self.tag)  # the reaper has done it already; a no-op then

    def __enter__(self) -> "Namespaces":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def _reap(tag: str) -> int:
    """The reaper: wait for the owner's pipe to close, then destroy the run's objects."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        while sys.stdin.buffer.read(4096):
            pass
    except OSError:
        pass
    destroy(tag)
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--reap":
        sys.exit(_reap(sys.argv[2]))
    print("usage: python -m splitinfer.runtime.netns --reap TAG", file=sys.stderr)
    sys.exit(2)
