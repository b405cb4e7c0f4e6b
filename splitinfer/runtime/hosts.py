"""Where the UAV workers run and what carries their bytes: the run's hosts and radio.

- ``hosts``: ``local`` (every worker a process of this host, Zenoh on loopback, large payloads by
  shared memory) or ``netns`` (one network namespace per UAV on a bridge the run creates, Zenoh
  over TCP with shared memory off, so every byte crosses a real kernel link; see
  :mod:`splitinfer.runtime.netns`).
- ``radio``: ``app`` (the worker releases its chunks at rho_ik) or ``tc`` (the kernel shapes each
  UAV-to-UAV link at rho_ik, changed every slot; the worker does not pace; see
  :mod:`splitinfer.runtime.shaping`). ``tc`` needs ``netns``.
- ``loss`` / ``jitter_ms``: random packet loss and delay on every UAV-to-UAV link (``netns``
  only; jitter needs the kernel's netem); the cost model does not predict them, the summary shows
  the drift.

A star (``star=True``: the swarm talks through a Zenoh router, ``launch --router`` or
``--hub``) has workers that connect to the hub alone and listen nowhere; across namespaces no
UAV can then reach another, only the hub (:class:`~splitinfer.runtime.netns.Namespaces`), and
the kernel's counters say what each UAV's link to the hub carried up and down.

:func:`open_hosts` is the one entry point, for ``launch`` and for benchmarks alike: a context
manager giving the hub endpoint, each worker's command prefix and flags, and a per-slot hook.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Mapping

from splitinfer.core.errors import UserError

HOSTS = ("local", "netns")
RADIOS = ("app", "tc")


@dataclass(frozen=True)
class HostsConfig:
    hosts: str = "local"  # "local" | "netns"
    radio: str = "app"  # "app": worker pacing | "tc": kernel shaping per link
    loss: float = 0.0  # fraction of packets the kernel drops on each UAV-to-UAV link
    jitter_ms: float = 0.0  # netem delay, uniform in 0..jitter_ms, on each UAV-to-UAV link

    def check(self, clock: str = "real") -> "HostsConfig":
        """One-line errors for combinations that cannot run."""
        if self.hosts not in HOSTS:
            raise UserError(f"--hosts must be one of {', '.join(HOSTS)}, got {self.hosts!r}")
        if self.radio not in RADIOS:
            raise UserError(f"--radio must be one of {', '.join(RADIOS)}, got {self.radio!r}")
        if not (0.0 <= self.loss < 1.0 and math.isfinite(self.loss)):
            raise UserError(f"--loss is a fraction in [0, 1), got {self.loss}")
        if not (0.0 <= self.jitter_ms <= 10_000 and math.isfinite(self.jitter_ms)):
            raise UserError(f"--jitter is milliseconds in [0, 10000], got {self.jitter_ms}")
        if self.hosts != "netns" and (self.radio == "tc" or self.loss or self.jitter_ms):
            raise UserError("--radio tc, --loss and --jitter shape kernel links between namespaces: add --hosts netns")
        if self.radio == "tc" and clock != "real":
            raise UserError("--radio tc shapes real time: it needs the real clock, not --clock virtual")
        return self

    def label(self) -> str:
        radio = "tc (kernel htb per link)" if self.radio == "tc" else "app (worker paces its chunks)"
        extra = [f"loss {self.loss:.1%}"] if self.loss else []
        extra += [f"jitter 0-{self.jitter_ms:g} ms"] if self.jitter_ms else []
        return ", ".join([radio, *extra])

    def to_json(self) -> dict:
        return {"hosts": self.hosts, "radio": self.radio, "loss": self.loss, "jitter_ms": self.jitter_ms}


class LocalHosts:
    """Every worker a plain process of this host on loopback (Zenoh may use shared memory)."""

    shared_memory = True

    def __init__(self, conf: HostsConfig, star: bool = False) -> None:
        self.conf = conf
        self.star = star

    def hub_listen(self) -> str:
        from devices.zconf import free_tcp_port

        return f"tcp/127.0.0.1:{free_tcp_port()}"

    def prefix(self, uav: int) -> list[str]:
        return []

    def worker_args(self, uav: int) -> tuple[str, ...]:
        return ()

    def enter_slot(self, rates: Mapping[tuple[int, int], float]) -> None:
        """The slot's rho_ik for every ordered pair (``splitinfer.core.channel.rate_table_bps``)."""

    def report(self) -> dict:
        return {**self.conf.to_json(), "label": self.conf.label(), "star": self.star}


class NetnsHosts(LocalHosts):
    """One namespace per UAV; links shaped (or not) by :class:`~splitinfer.runtime.shaping.LinkShaper`."""

    shared_memory = False

    def __init__(self, conf: HostsConfig, spaces, shaper, star: bool = False) -> None:
        super().__init__(conf, star)
        self.spaces = spaces
        self.shaper = shaper

    def hub_listen(self) -> str:
        from devices.zconf import free_tcp_port

        host = self.spaces.hub_address
        return f"tcp/{host}:{free_tcp_port(host)}"

    def prefix(self, uav: int) -> list[str]:
        return self.spaces.prefix(uav)

    def worker_args(self, uav: int) -> tuple[str, ...]:
        if self.star:
            return ("--no-shared-memory",)
        return ("--listen", f"tcp/{self.spaces.address(uav)}:0", "--no-shared-memory")

    def enter_slot(self, rates: Mapping[tuple[int, int], float]) -> None:
        self.shaper.set_rates(rates)
        self.shaper.start_loss()

    def report(self) -> dict:
        out = {**super().report(), "tag": self.spaces.tag, "subnet": str(self.spaces.subnet),
               "namespaces": list(self.spaces.names),
               "rate_changes": self.shaper.changes, "dropped_packets": self.shaper.dropped_packets()}
        if self.star:  # every byte goes up to the hub and down from it: no UAV-to-UAV link exists
            up_down = [self.spaces.link_bytes(u) for u in range(self.spaces.n_uavs)]
            return {**out, "uplink_bytes": sum(u for u, _ in up_down), "downlink_bytes": sum(d for _, d in up_down)}
        links = self.shaper.link_bytes()
        return {**out, "link_bytes": sum(links.values()),
                "links": {f"{i}->{k}": b for (i, k), b in sorted(links.items())}}


@contextmanager
def open_hosts(conf: HostsConfig, n_uavs: int, star: bool = False) -> Iterator[LocalHosts]:
    """The run's hosts, created on entry and removed on every exit (see :mod:`.netns`)."""
    if conf.hosts == "local":
        yield LocalHosts(conf, star)
        return
    from splitinfer.runtime.netns import Namespaces
    from splitinfer.runtime.shaping import LinkShaper

    with Namespaces(n_uavs, star=star) as spaces:
        shaper = LinkShaper(spaces, conf.radio == "tc", conf.loss, conf.jitter_ms)
        shaper.install()
        yield NetnsHosts(conf, spaces, shaper, star)
