"""The coordinator's slot loop: plan each slot, predict it, tell the workers, inject its requests.

Per slot t: the planner gets a :class:`~splitinfer.core.plan.SwarmState` and returns a
:class:`~splitinfer.core.plan.SlotPlan`; :func:`splitinfer.core.plan.evaluate` predicts every request's
latency; workers learn the slot's positions and the layers to hold (refusing over-budget sets);
requests whose UAVs refused or left fail at once, the rest go to the clock's injector
(:mod:`splitinfer.runtime.injectors`).

:class:`SlotLoop` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import dataclasses
import time

from splitinfer.core.channel import rate_table_bps
from splitinfer.core.errors import UserError
from splitinfer.runtime.records import RequestRecord
from splitinfer.core.wire import encode_msg, tensor_bytes


class SlotLoop:
    """Run the scenario's slots one after another."""

    def _run_slots(self) -> None:
        from splitinfer.core.plan import SwarmState, UavState

        s = self.s
        positions = dict(self.workload.start_cells)
        dilation_chosen = False
        base = self.faults.t0 if self.faults.t0 is not None else time.monotonic()  # the faults' clock
        self.slot_starts = []
        for t in range(s.slots):
            self.slot_starts.append(round(time.monotonic() - base, 4))
            self._admit_joiners()
            alive = [u for u in range(s.uavs) if u not in self.lost]
            reqs = self.workload.slot_requests(t)
            self.hooks.slot(t, s.slots, len(reqs))
            if not alive:
                for r in reqs:
                    self.records.fail(self.records.add(r, t, None, None, self.assets.label(r.image)), f"slot {t + 1}: no UAV left in the swarm")
                continue
            # a request whose camera UAV is gone is captured by the living UAV with the lowest id
            reqs = tuple(r if r.source in alive else dataclasses.replace(r, source=alive[0]) for r in reqs)
            uavs = tuple(UavState(u, self.uav_kind(u), positions[u]) for u in alive)
            state = SwarmState(s, self.profile, t, uavs, tuple(self.workload.hot_cells), reqs)
            plan, cost = self._plan(state, t)
            self.hooks.planned(t, state, plan, cost)
            for r in reqs:
                self.records.add(r, t, plan, cost.requests[r.request_id], self.assets.label(r.image))
            if reqs and not dilation_chosen:  # --time-dilation auto: from the first planned stages
                self._choose_dilation(state, plan)
                dilation_chosen = True
            refused = self._enter_slot(t, plan, reqs)
            self.records.log_slot(state, plan, self.slot_ready)
            runnable = []
            for r in reqs:
                rec = self.records[r.request_id]
                # rec, not r: a recovery while the slot was entered may have moved its camera or route
                blocked = [u for u in dict.fromkeys([rec.source, *rec.route]) if u in refused or u in self.lost]
                if blocked:
                    u = blocked[0]
                    self.records.fail(rec, refused.get(u, f"UAV {u} left the swarm before slot {t + 1}'s requests started"))
                else:
                    runnable.append(r)
            one_at_a_time = getattr(self, "issue", "at_offset") == "on_completion"
            if s.clock == "virtual":
                self._inject_virtual(runnable, one_at_a_time)
            else:
                self._inject_real(runnable, t, one_at_a_time)
            positions.update(plan.positions)  # a lost UAV keeps its last cell, where it may rejoin

    def _plan(self, state, t: int):
        """The planner's plan for the slot; with UAVs missing, greedy's when the planner cannot."""
        from planner.planners.registry import make_planner
        from splitinfer.core.plan import evaluate

        try:
            plan = self.planner.plan(state)
        except Exception as exc:
            if len(state.uavs) == self.s.uavs:
                raise
            self.hooks.phase(f"slot {t + 1}: planner {self.planner.name} cannot plan {len(state.uavs)} of "
                             f"{self.s.uavs} UAVs ({type(exc).__name__}); greedy plans this slot")
            plan = make_planner("greedy", self.s).plan(state)
        cost = evaluate(state, plan)
        if set(cost.requests) != {r.request_id for r in state.requests}:
            raise UserError(f"planner {self.planner.name} gave an unusable plan for slot {t + 1}: "
                            f"{'; '.join(cost.violations[:2])}")
        return plan, cost

    def _enter_slot(self, t: int, plan, reqs) -> dict[int, str]:
        from splitinfer.core.plan import layers_held

        live = [u for u in range(self.s.uavs) if u not in self.lost]
        uses = layers_held(live, {r.request_id: plan.routes[r.request_id] for r in reqs})
        hold: dict[int, set[int]] = {u: set(uses[u]) for u in live}
        self.current_slot, self.slot_positions, self.slot_holds = t, dict(plan.positions), hold
        self.slot_ready = {}
        # the kernel's link rates (under --radio tc) follow the slot's positions, as the workers' do;
        # under time dilation F every modeled second lasts F wall seconds, so a link carries rho / F
        f = getattr(self, "dilation", 1.0) or 1.0
        self.hosts.enter_slot({k: r / f for k, r in
                               rate_table_bps(self.s.channel.channel(), self.s.grid.grid(), plan.positions).items()})
        for u in live:
            self.swarm.send(u, encode_msg("slot", slot=t, positions={str(k): v for k, v in plan.positions.items()},
                                          hold=sorted(set(uses[u])), uses=sorted(uses[u]),
                                          roster=self._roster()))
        self.pump.until(lambda: all(u in self.slot_ready for u in live if u not in self.lost),
                         time.monotonic() + 120.0)
        refused = {}
        for u, ready in self.slot_ready.items():
            self.records.note_memory(u, ready)
        for u in live:
            ready = self.slot_ready.get(u)
            if u in self.lost:
                continue  # lost while the slot was entered: its requests were recovered, or fail as left
            if ready is None:
                refused[u] = f"UAV {u} did not confirm slot {t + 1}"
            elif not ready.get("ok"):
                refused[u] = ready.get("reason", f"UAV {u} refused slot {t + 1}")
            else:
                self.hooks.worker(u, "ready", f"holds {ready.get('hold')}")
        for u, why in refused.items():
            self.hooks.worker(u, "refused", why)
        return refused

    def _capture(self, rec: RequestRecord, capture_t: float | None = None) -> None:
        dtype, shape, data = tensor_bytes(self.images.images[rec.image])
        self.records.captured(rec.id, capture_t)
        self.swarm.send(rec.source, encode_msg("capture", run=self.records.run_id, request=rec.id, route=rec.route,
                                               dtype=dtype, shape=list(shape), capture_t=capture_t), data)
