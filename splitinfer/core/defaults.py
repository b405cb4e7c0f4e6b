"""The one table of per-net defaults every command and benchmark starts from.

Every command and benchmark resolves a scenario through the one resolver,
:func:`splitinfer.core.config.resolve_scenario`, which puts this table underneath whatever the
user set; :class:`~splitinfer.core.config.Scenario`'s own defaults are this table's row for
:data:`DEFAULT_NET`. So the same flags give the same scenario everywhere and
``splitinfer scenario`` shows exactly what ``launch`` would run.

Each net gets a slot length and a number of slots; the workload is always
:data:`REQUESTS_PER_SLOT` requests a slot on average (Poisson arrivals, conditioned on the total).
Four a slot fits the 5-UAV default swarm, whose capacity per slot is sum e_i * slot / sum c_j
(LeNet 37, AlexNet 13.4, VGG16 9.3 requests), while a single UAV's cap (8b) still binds (an
rpi-560 takes 3.1 AlexNet or 2.2 VGG16 requests a slot), so placement matters; it is also the
workload the bundled policies were trained on. The slot counts size a default ``launch`` to
about a minute of wall time on 2 cores, start-up included.

This module imports nothing heavy (no torch), so help and argument parsing stay fast.
"""
from __future__ import annotations

from dataclasses import dataclass

#: The net a command runs when none is given (by flag, ``--config`` or ``--set``).
DEFAULT_NET = "alexnet"

#: Mean requests per slot of every default workload.
REQUESTS_PER_SLOT = 4


@dataclass(frozen=True)
class NetDefaults:
    slot_s: float  # slot length; each UAV's compute cap per slot is e_i * slot_s (8b)
    slots: int  # time slots in a default run

    @property
    def requests(self) -> int:
        return REQUESTS_PER_SLOT * self.slots


#: Per net: slot length and slot count (requests = REQUESTS_PER_SLOT * slots).
NET_DEFAULTS = {
    "lenet": NetDefaults(slot_s=0.01, slots=25),  # 100 requests in 0.25 s of slots
    "alexnet": NetDefaults(slot_s=4.0, slots=6),  # 24 requests in 24 s
    "vgg16": NetDefaults(slot_s=60.0, slots=1),  # 4 requests in 60 s
}


def net_defaults(net: str) -> NetDefaults:
    """The row for ``net``; an unknown net gets AlexNet's row (validation rejects the net later)."""
    return NET_DEFAULTS.get(net, NET_DEFAULTS[DEFAULT_NET])


def default_overrides(net: str) -> dict:
    """The table's row as scenario settings (``net``, ``slot_s``, ``slots``, ``requests``)."""
    d = net_defaults(net)
    return {"net": net, "slot_s": d.slot_s, "slots": d.slots, "requests": d.requests}


def describe_defaults() -> str:
    """One line for help texts: the table as people read it."""
    rows = ", ".join(f"{net} {d.requests} over {d.slots} x {d.slot_s:g} s" for net, d in NET_DEFAULTS.items())
    return f"{REQUESTS_PER_SLOT} requests a slot: {rows}"
