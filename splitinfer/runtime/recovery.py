"""Requests going on around a lost UAV, in the slot it was lost in.

When a UAV is lost (:mod:`splitinfer.runtime.membership`), the current slot's unfinished
requests that need it are recovered, one loss at a time, when the event pump is free:

1. *locate*: every living worker says, for each affected request, the latest layer whose output
   it has (queued, computing, sending, or held until the next hop acknowledged it);
2. *re-plan*: each request keeps the layers already done (the furthest a living UAV has) and gets
   the cheapest suffix over the living UAVs (:func:`splitinfer.runtime.reroute.reroute`, the
   one cost model, the budgets the workers reported); workers whose layer sets grow are told
   to load them (a ``slot`` message for the same slot, :meth:`~splitinfer.runtime.entry.SlotEntry.load`);
3. *resume*: every living worker learns the new route; the one holding the activation sends it
   to the new next hop. A request no living UAV has restarts from its capture (at its capturing
   UAV, or the new route's first UAV when that one is gone too).

A request completes once: the coordinator takes the first result from the UAV that runs its
last layer (a later one is counted as a duplicate). :class:`Recovery` owns the losses waiting to
be recovered, the workers' answers to a locate, and the recovery counters.
"""
from __future__ import annotations

import time

from splitinfer.core.plan import layers_held
from splitinfer.core.messages import encode_msg
from splitinfer.runtime.reroute import reroute


class Recovery:
    #: how long the coordinator waits for workers to answer a locate or load new layers
    RECOVERY_WAIT_S = 3.0

    def __init__(self, swarm, pump, membership, entry, records, capture, assets, n_uavs: int) -> None:
        self._swarm = swarm
        self._pump = pump
        self._membership = membership
        self._entry = entry  # the slot the requests run in: its positions, rates and layers
        self._records = records
        self._capture = capture  # a request no living UAV has is captured again
        self._assets = assets
        self._n_uavs = n_uavs
        self._losses: list[tuple[int, str, float]] = []
        self._recovering = False
        self._located: dict[int, dict] = {}
        self._counters = {"rerouted": 0, "resumed": 0, "restarted": 0, "unrecoverable": 0}

    def counters(self) -> dict[str, int]:
        return dict(self._counters)

    def count(self, key: str) -> None:
        self._counters[key] = self._counters.get(key, 0) + 1

    def lost(self, uav: int, reason: str) -> None:
        """UAV ``uav`` left the roster: its requests are recovered once the pump is free."""
        self._losses.append((uav, reason, time.monotonic()))

    def located(self, uav: int, has: dict) -> None:
        self._located[uav] = has

    def recover_pending(self) -> None:
        """Recover every loss noted so far, one at a time (a wait inside recovery recovers nothing)."""
        if self._recovering or not self._losses:
            return
        self._recovering = True
        try:
            while self._losses:
                uav, reason, _at = self._losses.pop(0)
                self._recover(uav, reason)
        finally:
            self._recovering = False

    def _recover(self, uav: int, reason: str) -> None:
        records, entry, membership = self._records, self._entry, self._membership
        affected = [r for r in records.of_slot(entry.slot) if r.status == "pending"
                    and (uav == r.source or uav in r.route)]
        if not affected:
            return
        alive = entry.living()
        if not alive:
            for rec in affected:
                records.fail(rec, f"{reason}; no UAV left to take its requests")
            return
        # 1. who has what
        self._located = {}
        ids = [r.id for r in affected]
        for u in alive:
            self._swarm.send(u, encode_msg("locate", requests=ids))
        self._pump.until(lambda: all(u in self._located or membership.is_lost(u) for u in alive),
                         time.monotonic() + self.RECOVERY_WAIT_S)
        alive = entry.living()
        furthest: dict[int, int] = {}
        for u, has in self._located.items():
            if u in alive:
                for r, layer in has.items():
                    if str(r).isdigit() and isinstance(layer, int):
                        furthest[int(r)] = max(furthest.get(int(r), -1), layer)
        # 2. new routes, by the cost model, over the living UAVs, within the budgets they reported
        e = {u: membership.kind(u).mults_per_s for u in entry.positions()}
        memory = {u: membership.kind(u).memory_bytes for u in alive}
        holds = entry.holds()
        plans = {}
        for rec in affected:
            if rec.status != "pending":
                continue  # it finished while we asked
            keep = furthest.get(rec.id, -1)
            injected = records.was_captured(rec.id)
            source = rec.source if rec.source in alive else None
            if injected and keep < 0 and source is None:
                keep = 0  # restart from capture, at the new route's first UAV
            keep = max(keep, 0)
            route = reroute(self._assets.profile, source if source is not None else alive[0], rec.route, keep,
                            alive, e, entry.rate, memory, holds)
            if route is None:
                self._counters["unrecoverable"] += 1
                records.fail(rec, f"{reason}; no living UAV can hold its remaining layers")
                continue
            plans[rec.id] = (route, furthest.get(rec.id), source)
        # workers whose layer sets grow load them first (same slot, same positions)
        grow = entry.grow(route for route, _has, _src in plans.values())
        routes = {r.id: r.route for r in records.of_slot(entry.slot)}
        routes.update({rid: route for rid, (route, _has, _src) in plans.items()})
        refused = (entry.load(sorted(grow), layers_held(range(self._n_uavs), routes), self.RECOVERY_WAIT_S + 30.0)
                   if grow else {})
        # 3. resume, or restart from the capture
        for rid, (route, has, source) in plans.items():
            rec = records[rid]
            if rec.status != "pending":
                continue
            blocked = [u for u in route if u in refused]
            if blocked:
                records.fail(rec, f"{reason}; {refused[blocked[0]]}")
                continue
            rec.route = list(route)
            rec.rerouted += 1
            self._counters["rerouted"] += 1
            if not records.was_captured(rid):
                if source is None:
                    rec.source = route[0]  # its camera is gone: the first UAV of its new route captures
                continue  # not captured yet: it starts on the new route
            if has is not None:
                rec.resumed_from = has
                self._counters["resumed"] += 1
                for u in entry.living():
                    self._swarm.send(u, encode_msg("reroute", request=rid, route=list(route)))
            else:
                rec.resumed_from = -1
                self._counters["restarted"] += 1
                if source is None:
                    rec.source = route[0]
                # virtual clock: captured again at its modeled capture time (the loss takes none)
                self._capture.again(rec)
