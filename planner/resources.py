"""Residual memory and compute per UAV while a planner fills a slot (eqs. 8a, 8b)."""
from __future__ import annotations

from splitinfer.plan import SwarmState


class Ledger:
    """What each UAV has left this slot; ``candidates`` never offers a UAV that would break a cap."""

    def __init__(self, state: SwarmState) -> None:
        self.state = state
        self.profile = state.profile
        self.per_request = state.scenario.memory_mode == "per_request"
        self.mem_left = {u.uav_id: u.kind.memory_bytes for u in state.uavs}
        self.cpu_left = {u: state.compute_cap(u) for u in state.uav_ids}
        self.resident: dict[int, set[int]] = {u: set() for u in state.uav_ids}

    def mem_cost(self, uav: int, j: int) -> int:
        if not self.per_request and j in self.resident[uav]:
            return 0
        return self.profile.layers[j - 1].weight_bytes

    def fits(self, uav: int, j: int) -> bool:
        return (self.mem_cost(uav, j) <= self.mem_left[uav]
                and self.profile.layers[j - 1].mults <= self.cpu_left[uav] * (1 + 1e-12))

    def candidates(self, j: int, remaining_after: int = 0) -> list[int]:
        """UAVs that can take layer j; all UAVs if none can (the plan will then show a violation)."""
        ok = [u for u in self.state.uav_ids if self.fits(u, j)]
        return ok or list(self.state.uav_ids)

    def take(self, uav: int, j: int) -> None:
        self.mem_left[uav] -= self.mem_cost(uav, j)
        self.cpu_left[uav] -= self.profile.layers[j - 1].mults
        self.resident[uav].add(j)
