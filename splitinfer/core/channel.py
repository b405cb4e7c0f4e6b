"""Grid geometry and the UAV-to-UAV radio channel (paper eqs. 4 and 6), as pure functions.

Cells are numbered row-major from 0. The gain between two UAVs is h0 / d^2 with d the distance
between their cell centres (eq. 4), floored at the reference distance d0 = 1 m. The rate is
rho = B * log2(1 + P*h / (sigma^2 + I)) bits per second (eq. 6). The paper has no interference
term (I = 0); ``interference_activity`` > 0 adds I = activity * sum of P*h from every other UAV
to the receiver, i.e. each other UAV is assumed to transmit that fraction of the time (SINR).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

REFERENCE_DISTANCE_M = 1.0
#: cell pairs whose rate is kept per (channel, grid): every pair of a 16x16 grid, a few MB
MAX_KEPT_RATES = 65_536


@dataclass(frozen=True)
class Grid:
    rows: int
    cols: int
    cell_m: float

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    def center_m(self, cell: int) -> tuple[float, float]:
        r, c = divmod(cell, self.cols)
        return ((c + 0.5) * self.cell_m, (r + 0.5) * self.cell_m)

    def distance_m(self, a: int, b: int) -> float:
        (xa, ya), (xb, yb) = self.center_m(a), self.center_m(b)
        return max(math.hypot(xa - xb, ya - yb), REFERENCE_DISTANCE_M)

    def moves(self, a: int, b: int) -> int:
        """Cells travelled from a to b when diagonal moves are allowed (Chebyshev distance)."""
        (ra, ca), (rb, cb) = divmod(a, self.cols), divmod(b, self.cols)
        return max(abs(ra - rb), abs(ca - cb))

    def contains(self, cell: int) -> bool:
        return 0 <= cell < self.n_cells


@dataclass(frozen=True)
class Channel:
    bandwidth_hz: float
    tx_power_w: float
    noise_w: float
    h0: float
    interference_activity: float = 0.0

    def gain(self, distance_m: float) -> float:
        return self.h0 / distance_m**2

    def rate_bps(self, distance_m: float, interference_w: float = 0.0) -> float:
        snr = self.tx_power_w * self.gain(distance_m) / (self.noise_w + interference_w)
        return self.bandwidth_hz * math.log2(1.0 + snr)


def link_rate_bps(channel: Channel, grid: Grid, tx_cell: int, rx_cell: int,
                  other_cells: Sequence[int] = ()) -> float:
    """rho between UAVs in two cells; ``other_cells`` are the rest of the swarm (interferers)."""
    interference = 0.0
    if channel.interference_activity > 0.0:
        interference = channel.interference_activity * sum(
            channel.tx_power_w * channel.gain(grid.distance_m(c, rx_cell)) for c in other_cells
        )
    return channel.rate_bps(grid.distance_m(tx_cell, rx_cell), interference)


def rate_table_bps(channel: Channel, grid: Grid, positions: Mapping[int, int]) -> dict[tuple[int, int], float]:
    """rho_ik for every ordered pair of UAVs at ``positions`` (uav id -> cell)."""
    table = {}
    if channel.interference_activity > 0.0:  # the rest of the swarm interferes: every pair is its own
        for i, ci in positions.items():
            for k, ck in positions.items():
                if i != k:
                    others = [c for u, c in positions.items() if u not in (i, k)]
                    table[(i, k)] = link_rate_bps(channel, grid, ci, ck, others)
        return table
    rate = cell_pair_rate(channel, grid)
    for i, ci in positions.items():
        for k, ck in positions.items():
            if i != k:
                table[(i, k)] = rate(ci, ck)
    return table


def cell_pair_rate(channel: Channel, grid: Grid) -> Callable[[int, int], float]:
    """``rate(tx_cell, rx_cell)`` without interference: :func:`link_rate_bps` of that pair, the
    same value to the bit, each pair computed once per (channel, grid) and kept."""
    kept = _pair_rates(channel, grid)

    def rate(a: int, b: int) -> float:
        r = kept.get((a, b))
        if r is None:
            r = link_rate_bps(channel, grid, a, b)
            if len(kept) < MAX_KEPT_RATES:
                kept[(a, b)] = r
        return r
    return rate


@functools.lru_cache(maxsize=16)
def _pair_rates(channel: Channel, grid: Grid) -> dict[tuple[int, int], float]:
    """The rates between cells found so far on ``grid`` under ``channel`` without interference,
    by (tx cell, rx cell)."""
    return {}


def transfer_s(n_bytes: int, rate_bps: float) -> float:
    """Seconds to send ``n_bytes`` at ``rate_bps`` (eq. 11, with bytes turned into bits)."""
    return 8.0 * n_bytes / rate_bps
