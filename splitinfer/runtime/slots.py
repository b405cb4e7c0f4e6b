"""The coordinator's slot loop: plan each slot, predict it, tell the workers, inject its requests.

Per slot t: the planner gets a :class:`~splitinfer.plan.SwarmState` and returns a
:class:`~splitinfer.plan.SlotPlan`; :func:`splitinfer.plan.evaluate` predicts every request's
latency; workers learn the slot's positions and the layers to hold (refusing over-budget sets);
requests whose UAVs refused or left fail at once, the rest go to the clock's injector
(:mod:`splitinfer.runtime.injectors`).

:class:`SlotLoop` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time

from splitinfer.config import DEVICE_KINDS
from splitinfer.errors import UserError
from splitinfer.runtime.records import RequestRecord
from splitinfer.wire import encode_msg, tensor_bytes


class SlotLoop:
    """Run the scenario's slots one after another."""

    def _run_slots(self) -> None:
        from splitinfer.plan import SwarmState, UavState, evaluate

        s = self.s
        positions = dict(self.workload.start_cells)
        virtual_t = 0.0
        for t in range(s.slots):
            reqs = self.workload.slot_requests(t)
            self.hooks.slot(t, s.slots, len(reqs))
            uavs = tuple(UavState(u, DEVICE_KINDS[self.kinds[u].name], positions[u]) for u in range(s.uavs))
            state = SwarmState(s, self.profile, t, uavs, tuple(self.workload.hot_cells), reqs)
            plan = self.planner.plan(state)
            cost = evaluate(state, plan)
            if set(cost.requests) != {r.request_id for r in reqs}:
                raise UserError(f"planner {self.planner.name} gave an unusable plan for slot {t}: "
                                f"{'; '.join(cost.violations[:2])}")
            labels = self.images.labels
            for r in reqs:
                c = cost.requests[r.request_id]
                self.records[r.request_id] = RequestRecord(
                    id=r.request_id, slot=t, source=r.source, image=r.image,
                    route=list(plan.routes[r.request_id]), positions=dict(plan.positions),
                    predicted_s=c.predicted_s, isolated_s=c.isolated_s, predicted_bytes=c.shared_bytes,
                    label=labels[r.image] if labels else None)
            refused = self._enter_slot(t, plan, reqs)
            self.slot_log.append((state, plan, dict(self.slot_ready)))
            runnable = []
            for r in reqs:
                rec = self.records[r.request_id]
                blocked = [u for u in dict.fromkeys([r.source, *rec.route]) if u in refused or u in self.lost]
                if blocked:
                    u = blocked[0]
                    self._fail(rec, refused.get(u, f"UAV {u} left the swarm"))
                else:
                    runnable.append(r)
            one_at_a_time = getattr(self, "issue", "at_offset") == "on_completion"
            if s.clock == "virtual":
                virtual_t = self._inject_virtual(runnable, virtual_t, one_at_a_time)
                virtual_t = max(virtual_t, 0.0)
            else:
                self._inject_real(runnable, t, one_at_a_time)
            positions = dict(plan.positions)

    def _enter_slot(self, t: int, plan, reqs) -> dict[int, str]:
        hold: dict[int, set[int]] = {u: set() for u in range(self.s.uavs)}
        for r in reqs:
            for j, u in enumerate(plan.routes[r.request_id], start=1):
                hold[u].add(j)
        self.slot_ready = {}
        live = [u for u in range(self.s.uavs) if u not in self.lost]
        for u in live:
            self.swarm.send(u, encode_msg("slot", slot=t, positions={str(k): v for k, v in plan.positions.items()},
                                          hold=sorted(hold[u]), roster=self._roster()))
        self._pump_until(lambda: all(u in self.slot_ready for u in live if u not in self.lost),
                         time.monotonic() + 120.0)
        refused = {}
        for u in live:
            ready = self.slot_ready.get(u)
            if ready is None:
                refused[u] = f"UAV {u} did not confirm slot {t}"
            elif not ready.get("ok"):
                refused[u] = ready.get("reason", f"UAV {u} refused slot {t}")
            else:
                self.hooks.worker(u, "ready", f"holds {ready.get('hold')}")
        for u, why in refused.items():
            self.hooks.worker(u, "refused", why)
        return refused

    def _capture(self, rec: RequestRecord, capture_t: float | None = None) -> None:
        dtype, shape, data = tensor_bytes(self.images.images[rec.image])
        self.injected_at[rec.id] = time.monotonic()
        self.swarm.send(rec.source, encode_msg("capture", run=self.run_id, request=rec.id, route=rec.route,
                                               dtype=dtype, shape=list(shape), capture_t=capture_t), data)
