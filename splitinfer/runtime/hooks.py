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


class HookFanout(Hooks):
    """Every event to each of several hooks, in order (e.g. the terminal view and the dashboard).

    A method only some of them have (a bench progress bar's ``begin``, ``total``, ``grow``) goes
    to those that have it; one none of them has is missing here too, so ``hasattr`` still tells.
    """

    def __init__(self, *hooks: Hooks) -> None:
        self.hooks = hooks

    def phase(self, text: str) -> None:
        for h in self.hooks:
            h.phase(text)

    def worker(self, uav: int, state: str, detail: str = "") -> None:
        for h in self.hooks:
            h.worker(uav, state, detail)

    def slot(self, slot: int, n_slots: int, n_requests: int) -> None:
        for h in self.hooks:
            h.slot(slot, n_slots, n_requests)

    def planned(self, slot: int, state, plan, cost) -> None:
        for h in self.hooks:
            h.planned(slot, state, plan, cost)

    def request(self, record: RequestRecord) -> None:
        for h in self.hooks:
            h.request(record)

    def close(self) -> None:
        for h in self.hooks:
            h.close()

    def __getattr__(self, name: str):
        if name.startswith("__") or name == "hooks":
            raise AttributeError(name)
        targets = [getattr(h, name) for h in self.hooks if hasattr(h, name)]
        if not targets:
            raise AttributeError(name)

        def fan(*args, **kwargs):
            for t in targets:
                t(*args, **kwargs)

        return fan
