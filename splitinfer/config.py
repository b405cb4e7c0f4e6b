"""Scenarios as data: device kinds, channel, grid, presets, and user overrides.

A :class:`Scenario` is parsed once at the edge (CLI flags, a TOML file, ``--set key=value``)
and handed down whole; nothing below the CLI reads flags or globals.

Presets:
- ``default``: B = 20 MHz, h0 = 1e-3 (20-100 Mbit/s over 20-113 m, like one Wi-Fi stream),
  real clock.
- ``paper``: the paper's Table 2 as written (B = 1 kHz), which makes one AlexNet hop take
  minutes, so it runs on a virtual clock: compute is real, modeled waits are added up instead of
  slept, and every latency it reports is labelled as modeled.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from splitinfer.channel import Channel, Grid
from splitinfer.errors import UserError
from splitinfer.nets import NET_NAMES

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

#: Default slot length per net. The default workload (20 requests over 5 slots, about 4 a slot)
#: must fit the 5-UAV default swarm, whose capacity per slot is sum e_i * slot / sum c_j:
#: LeNet 37, AlexNet 13.4, VGG16 9.3 requests; a single UAV's cap (8b) still binds (an rpi-560
#: takes 3.1 AlexNet or 2.2 VGG16 requests a slot), so placement matters.
NET_SLOT_S = {"lenet": 0.01, "alexnet": 4.0, "vgg16": 60.0}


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

    net: str = "lenet"
    uavs: int = 5
    devices: tuple[str, ...] = DEFAULT_DEVICE_MIX  # cycled over the UAVs
    grid: GridConfig = field(default_factory=GridConfig)
    hot_cells: tuple[int, ...] = ()  # empty: pick ``n_hot_cells`` from the seed
    n_hot_cells: int = 2
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    slot_s: float | None = None  # slot length; cap per slot is e_i * slot_s (8b); None: the net's default
    slots: int = 5
    requests: int = 20  # total over the run (Poisson arrivals, conditioned on the count)
    seed: int = 0
    clock: str = "real"  # "real" or "virtual" (modeled waits, not slept)
    memory_mode: str = "resident"  # "resident": distinct layers per UAV; "per_request": eq. 8a literally
    mobility_cells: int = 0  # most cells a UAV may move per slot; 0 = unlimited
    weights: str | None = None  # state-dict file; None = bundled (LeNet) or seeded
    preset: str = "default"

    def __post_init__(self) -> None:
        if self.slot_s is None:
            object.__setattr__(self, "slot_s", NET_SLOT_S.get(self.net, 1.0))

    def device_kinds(self) -> list[DeviceKind]:
        return [DEVICE_KINDS[self.devices[i % len(self.devices)]] for i in range(self.uavs)]

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {"channel.bandwidth_hz": 1e3, "clock": "virtual"},
}


def _field_types(cls) -> dict[str, Any]:
    return {f.name: f for f in fields(cls)}


def _coerce(value: Any, current: Any, key: str) -> Any:
    """Turn a CLI/TOML value into the type of the field it replaces."""
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                return value.lower() in ("1", "true", "yes", "on")
            return bool(value)
        if isinstance(current, tuple):
            items = value.split(",") if isinstance(value, str) else list(value)
            items = [i.strip() if isinstance(i, str) else i for i in items if i != ""]
            return tuple(int(i) for i in items) if key == "hot_cells" else tuple(str(i) for i in items)
        if isinstance(current, int) and not isinstance(current, bool):
            f = float(value)
            if not f.is_integer():
                raise ValueError
            return int(f)
        if isinstance(current, float) or key.endswith("slot_s"):
            return float(value)
        if current is None or isinstance(current, str):
            return None if value in (None, "", "none") else str(value)
    except (TypeError, ValueError):
        pass
    raise UserError(f"bad value for {key}: {value!r}")


def apply_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """Apply dotted-key overrides (``channel.bandwidth_hz``) and return a new, validated scenario."""
    for key, value in overrides.items():
        scenario = _set(scenario, key.split("."), value, key)
    return validate(scenario)


def _set(obj: Any, path: list[str], value: Any, full_key: str) -> Any:
    known = _field_types(type(obj))
    name = path[0].replace("-", "_")
    if name not in known:
        raise UserError(f"unknown setting {full_key!r}; known here: {', '.join(sorted(known))}")
    current = getattr(obj, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise UserError(f"setting {full_key!r}: {name} has no sub-settings")
        return replace(obj, **{name: _set(current, path[1:], value, full_key)})
    if dataclasses.is_dataclass(current):
        if not isinstance(value, dict):
            raise UserError(f"setting {full_key!r} needs a table of sub-settings")
        for k, v in value.items():
            current = _set(current, [k], v, f"{full_key}.{k}")
        return replace(obj, **{name: current})
    return replace(obj, **{name: _coerce(value, current, full_key)})


def flatten_toml(table: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_toml(v, key + "."))
        else:
            out[key] = v
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    import tomllib

    path = Path(path)
    if not path.is_file():
        raise UserError(f"config file not found: {path}")
    try:
        return flatten_toml(tomllib.loads(path.read_text()))
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"config file {path} is not valid TOML: {exc}") from None


def resolve_scenario(preset: str = "default", toml_path: str | Path | None = None,
                     overrides: dict[str, Any] | None = None, base: Scenario | None = None) -> Scenario:
    """Preset, then TOML file, then explicit overrides: later wins."""
    if preset not in PRESETS:
        raise UserError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    merged: dict[str, Any] = dict(PRESETS[preset])
    if toml_path is not None:
        merged.update(read_toml(toml_path))
    merged.update(overrides or {})
    merged["preset"] = preset
    if "slot_s" not in merged:  # the slot length follows the net unless set explicitly
        merged["slot_s"] = NET_SLOT_S.get(str(merged.get("net", (base or Scenario()).net)), 1.0)
    return apply_overrides(base or Scenario(), merged)


def validate(s: Scenario) -> Scenario:
    """One-line errors for settings that cannot run."""
    if s.net not in NET_NAMES:
        raise UserError(f"unknown net {s.net!r}; choose one of {', '.join(NET_NAMES)}")
    if s.uavs < 1:
        raise UserError(f"--uavs must be at least 1, got {s.uavs}")
    unknown = [d for d in s.devices if d not in DEVICE_KINDS]
    if unknown or not s.devices:
        raise UserError(f"unknown device kind {unknown[0] if unknown else ''!r}; "
                        f"choose from {', '.join(DEVICE_KINDS)}")
    if s.grid.rows < 1 or s.grid.cols < 1 or not (s.grid.cell_m > 0 and math.isfinite(s.grid.cell_m)):
        raise UserError("the grid needs at least one row and column and a positive, finite cell size")
    if s.uavs > s.grid.rows * s.grid.cols:
        raise UserError(f"{s.uavs} UAVs do not fit a {s.grid.rows}x{s.grid.cols} grid (one UAV per cell)")
    c = s.channel
    for name in ("bandwidth_hz", "tx_power_w", "noise_w", "h0"):
        value = getattr(c, name)
        if not (value > 0 and math.isfinite(value)):
            raise UserError(f"channel {name} must be positive, got {value}")
    if not (c.interference_activity >= 0 and math.isfinite(c.interference_activity)):
        raise UserError("channel interference_activity must be finite and >= 0")
    _check_links(s)
    hot = s.hot_cells or ()
    if any(not 0 <= h < s.grid.rows * s.grid.cols for h in hot) or len(set(hot)) != len(hot):
        raise UserError(f"hot cells must be distinct cells of the {s.grid.rows}x{s.grid.cols} grid")
    n_hot = len(hot) or s.n_hot_cells
    if n_hot > s.uavs:
        raise UserError(f"{n_hot} hot cells need at least {n_hot} UAVs (one must cover each)")
    if n_hot < 0:
        raise UserError("n_hot_cells must be >= 0")
    if not (s.slot_s > 0 and math.isfinite(s.slot_s)) or s.slots < 1:
        raise UserError("slots must be >= 1 and slot_s positive and finite")
    if s.requests < 0:
        raise UserError("requests must be >= 0")
    if s.clock not in ("real", "virtual"):
        raise UserError(f"clock must be 'real' or 'virtual', got {s.clock!r}")
    if s.memory_mode not in ("resident", "per_request"):
        raise UserError(f"memory_mode must be 'resident' or 'per_request', got {s.memory_mode!r}")
    if s.mobility_cells < 0:
        raise UserError("mobility_cells must be >= 0 (0 = unlimited)")
    return s


def _check_links(s: Scenario) -> None:
    """The weakest link (across the grid's diagonal, every other UAV interfering) must carry bits."""
    from splitinfer.channel import link_rate_bps

    grid, channel = s.grid.grid(), s.channel.channel()
    interferers = [0] * max(s.uavs - 2, 0)  # as close to the receiver as any UAV can be
    worst = link_rate_bps(channel, grid, grid.n_cells - 1, 0, interferers) if grid.n_cells > 1 else 1.0
    if not (worst > 0 and math.isfinite(worst)):
        raise UserError(f"the channel gives {worst:g} bit/s across the grid ({s.grid.rows}x{s.grid.cols} cells "
                        f"of {s.grid.cell_m:g} m): no activation could ever arrive")


def parse_set_args(items: list[str]) -> dict[str, str]:
    """``--set key=value`` pairs from the CLI."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set takes key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out
