"""Progress and observation hooks the coordinator calls (see :mod:`splitinfer.runtime.progress`)."""
from __future__ import annotations

from splitinfer.runtime.records import RequestRecord


class Hooks:
    """Progress and observation hooks; the default does nothing (see runtime.progress)."""

    def phase(self, text: str) -> None: ...
    def worker(self, uav: int, state: str, detail: str = "") -> None: ...
    def slot(self, slot: int, n_slots: int, n_requests: int) -> None: ...
    def planned(self, slot: int, state, plan, cost) -> None:
        """A slot's :class:`~splitinfer.core.plan.SwarmState`, the planner's
        :class:`~splitinfer.core.plan.SlotPlan` and its evaluation (predicted latencies), before
        its requests start."""

    def request(self, record: RequestRecord) -> None: ...
    def close(self) -> None: ...
