"""Validation of a scenario: one-line errors for settings that cannot run.

:class:`~splitinfer.core.config.scenario.Scenario` calls :func:`validate` when it is made, so a
scenario built directly, by :func:`dataclasses.replace` or from overrides is always checked.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from splitinfer.core.caps import MEMORY_MODES
from splitinfer.core.errors import UserError

if TYPE_CHECKING:  # a type only: Scenario calls validate() when it is made
    from splitinfer.core.config.scenario import Scenario


def validate(s: Scenario) -> Scenario:
    """One-line errors for settings that cannot run."""
    from splitinfer.core.netnames import NET_NAMES  # not splitinfer.core.nets: the CLI's checks run before torch is imported

    if s.net not in NET_NAMES:
        raise UserError(f"unknown net {s.net!r}; choose one of {', '.join(NET_NAMES)}")
    if s.uavs < 1:
        raise UserError(f"--uavs must be at least 1, got {s.uavs}")
    known = s.known_kinds()
    unknown = [d for d in s.devices if d not in known]
    if unknown or not s.devices:
        raise UserError(f"unknown device kind {unknown[0] if unknown else ''!r}; "
                        f"choose from {', '.join(known)} or give a kind file (splitinfer calibrate)")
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
    if s.memory_mode not in MEMORY_MODES:
        raise UserError(f"memory_mode must be 'resident' or 'per_request', got {s.memory_mode!r}")
    if s.mobility_cells < 0:
        raise UserError("mobility_cells must be >= 0 (0 = unlimited)")
    return s


def _check_links(s: Scenario) -> None:
    """The weakest link (across the grid's diagonal, every other UAV interfering) must carry bits."""
    from splitinfer.core.channel import link_rate_bps

    grid, channel = s.grid.grid(), s.channel.channel()
    interferers = [0] * max(s.uavs - 2, 0)  # as close to the receiver as any UAV can be
    worst = link_rate_bps(channel, grid, grid.n_cells - 1, 0, interferers) if grid.n_cells > 1 else 1.0
    if not (worst > 0 and math.isfinite(worst)):
        raise UserError(f"the channel gives {worst:g} bit/s across the grid ({s.grid.rows}x{s.grid.cols} cells "
                        f"of {s.grid.cell_m:g} m): no activation could ever arrive")
