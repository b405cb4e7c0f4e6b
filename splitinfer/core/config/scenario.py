"""Scenarios as data: device kinds, channel, grid, and the :class:`Scenario` that holds them.

A :class:`Scenario` is parsed once at the edge (CLI flags, a TOML file, ``--set key=value``:
:mod:`splitinfer.core.config.overrides`) and handed down whole; nothing below the CLI reads flags or
globals. Every Scenario is validated when it is made (:mod:`splitinfer.core.config.validation`),
built directly or with :func:`dataclasses.replace`, so none that cannot run exists.

Presets:
- ``default``: B = 20 MHz, h0 = 1e-3 (20-100 Mbit/s over 20-113 m, like one Wi-Fi stream),
  real clock.
- ``paper``: the paper's Table 2 as written (B = 1 kHz), which makes one AlexNet hop take
  minutes, so it runs on a virtual clock: compute is real, modeled waits are added up instead of
  slept, and every latency it reports is labelled as modeled.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from splitinfer.core.channel import Channel, Grid
from splitinfer.core.defaults import DEFAULT_NET, NET_DEFAULTS, net_defaults

MIB = 1 << 20


@dataclass(frozen=True)
class DeviceKind:
    """An emulated UAV computer: multiplications per second (e_i) and a weight-memory budget."""

    name: str
    mults_per_s: float
    memory_bytes: int


#: Raspberry Pi 3B+ class boards; e_i in multiplications per second, per the paper's source.
#: 1 GB RAM each, of which 512 MiB is budgeted for layer weights (the OS and runtime use the rest).
DEVICE_KINDS = {
    "rpi-560": DeviceKind("rpi-560", 560e6, 512 * MIB),
    "rpi-512": DeviceKind("rpi-512", 512e6, 512 * MIB),
    "rpi-256": DeviceKind("rpi-256", 256e6, 512 * MIB),
}
DEFAULT_DEVICE_MIX = ("rpi-560", "rpi-512", "rpi-256")

#: Default slot length per net, from the one per-net table (:mod:`splitinfer.core.defaults`, which
#: also says why these lengths and 4 requests a slot).
NET_SLOT_S = {net: d.slot_s for net, d in NET_DEFAULTS.items()}


@dataclass(frozen=True)
class ChannelConfig:
    bandwidth_hz: float = 20e6
    tx_power_w: float = 0.1
    noise_w: float = 7.9e-9
    h0: float = 1e-3
    interference_activity: float = 0.0  # 0 = the paper's plain SNR; >0 adds an SINR term

    def channel(self) -> Channel:
        return Channel(self.bandwidth_hz, self.tx_power_w, self.noise_w, self.h0, self.interference_activity)


@dataclass(frozen=True)
class GridConfig:
    rows: int = 5
    cols: int = 5
    cell_m: float = 20.0

    def grid(self) -> Grid:
        return Grid(self.rows, self.cols, self.cell_m)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a run, independent of which planner or backend executes it."""

    net: str = DEFAULT_NET
    uavs: int = 5
    devices: tuple[str, ...] = DEFAULT_DEVICE_MIX  # cycled over the UAVs
    grid: GridConfig = field(default_factory=GridConfig)
    hot_cells: tuple[int, ...] = ()  # empty: pick ``n_hot_cells`` from the seed
    n_hot_cells: int = 2
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    slot_s: float | None = None  # slot length; cap per slot is e_i * slot_s (8b); None: the net's default
    slots: int = net_defaults(DEFAULT_NET).slots  # resolve_scenario takes the net's row of the table
    requests: int = net_defaults(DEFAULT_NET).requests  # over the run (Poisson arrivals, conditioned on the count)
    seed: int = 0
    clock: str = "real"  # "real" or "virtual" (modeled waits, not slept)
    memory_mode: str = "resident"  # "resident": distinct layers per UAV; "per_request": eq. 8a literally
    mobility_cells: int = 0  # most cells a UAV may move per slot; 0 = unlimited
    weights: str | None = None  # state-dict file; None = bundled (LeNet) or seeded
    preset: str = "default"
    custom_kinds: tuple[DeviceKind, ...] = ()  # kinds from TOML (splitinfer calibrate), beside DEVICE_KINDS

    def __post_init__(self) -> None:
        from splitinfer.core.config.validation import validate

        if self.slot_s is None:
            object.__setattr__(self, "slot_s", NET_SLOT_S.get(self.net, 1.0))
        validate(self)

    def known_kinds(self) -> dict[str, DeviceKind]:
        return {**DEVICE_KINDS, **{k.name: k for k in self.custom_kinds}}

    def device_kinds(self) -> list[DeviceKind]:
        known = self.known_kinds()
        return [known[self.devices[i % len(self.devices)]] for i in range(self.uavs)]

    def to_json(self) -> dict:
        return dataclasses.asdict(self)
