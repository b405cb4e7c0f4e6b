"""Workers lost and found mid-run: the roster shrinks at once, requests go on around the gap.

A UAV is lost when its liveliness token goes (a killed process is seen in milliseconds, a
frozen one when its link lease runs out) or its process exits. It leaves the roster at once
(its session is no longer accepted) and the current slot's unfinished requests that need it are
recovered, one loss at a time, from the event pump:

1. *locate*: every living worker says, for each affected request, the latest layer whose output
   it has (queued, computing, sending, or held until the next hop acknowledged it);
2. *re-plan*: each request keeps the layers already done (the furthest a living UAV has) and gets
   the cheapest suffix over the living UAVs (:func:`splitinfer.runtime.reroute.reroute`, the
   one cost model, the budgets the workers reported); workers whose layer sets grow are told
   to load them (a ``slot`` message for the same slot);
3. *resume*: every living worker learns the new route; the one holding the activation sends it
   to the new next hop. A request no living UAV has restarts from its capture (at its capturing
   UAV, or the new route's first UAV when that one is gone too).

A request completes once: the coordinator takes the first result from the UAV that runs its
last layer. A UAV that says hello again (a frozen one after it thawed, or a new process) is
configured again and used from the next slot once it reached every peer still alive: a peer
lost while the joiner waited for it does not keep it out; a living one it has not reached yet
gets it configured again (another bounded wait) at the next slot.

:class:`Failures` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time

from splitinfer.core.plan import layers_held
from splitinfer.core.wire import encode_msg


class Failures:
    """Losses, recovery and (re)joins; state: ``lost``, ``joining``, ``_losses``, ``recovery``."""

    #: how long the coordinator waits for workers to answer a locate or load new layers
    RECOVERY_WAIT_S = 3.0
    #: how long a (re)joining worker waits for its peers before it answers; one that has not
    #: reached a living peer by then is configured again at the next slot
    REJOIN_MATCH_TIMEOUT_S = 10.0

    def _init_failures(self) -> None:
        self.joining: dict[int, float] = {}  # uav -> when its hello came (configured again)
        self._losses: list[tuple[int, str, float]] = []
        self._recovering = False
        self._located: dict[int, dict] = {}
        self.recovery = {"rerouted": 0, "resumed": 0, "restarted": 0, "unrecoverable": 0}
        self.current_slot: int | None = None
        self.slot_positions: dict[int, int] = {}
        self.slot_holds: dict[int, set[int]] = {}

    def _worker_lost(self, uav: int, reason: str) -> None:
        """Called from the pump; the roster shrinks now, recovery runs when the pump is free."""
        self.lost.add(uav)
        self.joining.pop(uav, None)
        self.swarm.verifier.roster.pop(uav, None)
        self.hooks.worker(uav, "gone", reason)
        self.faults.lost(uav, time.monotonic())
        self._losses.append((uav, reason, time.monotonic()))
        # virtual clock: a stage parked on the lost UAV never runs; recovery parks its successor
        for rid in [r for r, (_t, u) in self.ready_stage.items() if u == uav]:
            del self.ready_stage[rid]

    def _recover_pending(self) -> None:
        if self._recovering or not self._losses:
            return
        self._recovering = True
        try:
            while self._losses:
                uav, reason, _at = self._losses.pop(0)
                self._recover(uav, reason)
        finally:
            self._recovering = False

    def _affected(self, uav: int) -> list:
        return [r for r in self.records.values() if r.status == "pending" and r.slot == self.current_slot
                and (uav == r.source or uav in r.route)]

    def _recover(self, uav: int, reason: str) -> None:
        from splitinfer.core.channel import rate_table_bps
        from splitinfer.runtime.reroute import reroute

        affected = self._affected(uav)
        if not affected:
            return
        alive = self._alive()
        if not alive:
            for rec in affected:
                self.records.fail(rec, f"{reason}; no UAV left to take its requests")
            return
        # 1. who has what
        self._located = {}
        ids = [r.id for r in affected]
        for u in alive:
            self.swarm.send(u, encode_msg("locate", requests=ids))
        self.pump.until(lambda: all(u in self._located or u in self.lost for u in alive),
                         time.monotonic() + self.RECOVERY_WAIT_S)
        alive = self._alive()
        furthest: dict[int, int] = {}
        for u, has in self._located.items():
            if u in alive:
                for r, layer in has.items():
                    if str(r).isdigit() and isinstance(layer, int):
                        furthest[int(r)] = max(furthest.get(int(r), -1), layer)
        # 2. new routes, by the cost model, over the living UAVs, within the budgets they reported
        table = rate_table_bps(self.s.channel.channel(), self.s.grid.grid(), self.slot_positions)
        rates = lambda i, k: table[(i, k)]  # noqa: E731
        e = {u: self.uav_kind(u).mults_per_s for u in self.slot_positions}
        memory = {u: self.uav_kind(u).memory_bytes for u in alive}
        plans = {}
        for rec in affected:
            if rec.status != "pending":
                continue  # it finished while we asked
            keep = furthest.get(rec.id, -1)
            injected = self.records.was_captured(rec.id)
            source = rec.source if rec.source in alive else None
            if injected and keep < 0 and source is None:
                keep = 0  # restart from capture, at the new route's first UAV
            keep = max(keep, 0)
            route = reroute(self.profile, source if source is not None else alive[0], rec.route, keep,
                            alive, e, rates, memory, self.slot_holds)
            if route is None:
                self.recovery["unrecoverable"] += 1
                self.records.fail(rec, f"{reason}; no living UAV can hold its remaining layers")
                continue
            plans[rec.id] = (route, furthest.get(rec.id), source)
        # workers whose layer sets grow load them first (same slot, same positions)
        grow = {}
        for rid, (route, _has, _src) in plans.items():
            for j, u in enumerate(route, start=1):
                if j not in self.slot_holds.setdefault(u, set()):
                    grow.setdefault(u, set()).add(j)
        for u in grow:
            self.slot_holds[u] |= grow[u]
        routes = {r.id: r.route for r in self.records.values() if r.slot == self.current_slot}
        routes.update({rid: route for rid, (route, _has, _src) in plans.items()})
        refused = self._load(sorted(grow), layers_held(range(self.s.uavs), routes)) if grow else {}
        # 3. resume, or restart from the capture
        for rid, (route, has, source) in plans.items():
            rec = self.records[rid]
            if rec.status != "pending":
                continue
            blocked = [u for u in route if u in refused]
            if blocked:
                self.records.fail(rec, f"{reason}; {refused[blocked[0]]}")
                continue
            rec.route = list(route)
            rec.rerouted += 1
            self.recovery["rerouted"] += 1
            if not self.records.was_captured(rid):
                if source is None:
                    rec.source = route[0]  # its camera is gone: the first UAV of its new route captures
                continue  # not captured yet: it starts on the new route
            if has is not None:
                rec.resumed_from = has
                self.recovery["resumed"] += 1
                for u in self._alive():
                    self.swarm.send(u, encode_msg("reroute", request=rid, route=list(route)))
            else:
                rec.resumed_from = -1
                self.recovery["restarted"] += 1
                if source is None:
                    rec.source = route[0]
                # virtual clock: captured again at its modeled capture time (the loss takes none)
                self._capture(rec, capture_t=self.records.capture_t(rid))

    def _load(self, uavs: list[int], uses: dict[int, list[int]]) -> dict[int, str]:
        """Tell ``uavs`` their grown layer sets for the current slot (``uses``: each UAV's layers,
        one entry per request, the old routes and the new); the reasons of those refusing."""
        for u in uavs:  # only theirs: the slot's own answers may still be coming in (a loss mid-_enter_slot)
            self.slot_ready.pop(u, None)
            self.swarm.send(u, encode_msg("slot", slot=self.current_slot, hold=sorted(self.slot_holds[u]),
                                          uses=sorted(uses[u]),
                                          positions={str(k): v for k, v in self.slot_positions.items()},
                                          roster=self._roster()))

        def answered(u: int) -> bool:  # to this load, not to the slot's first message
            ready = self.slot_ready.get(u)
            return ready is not None and (not ready.get("ok") or set(ready.get("hold", [])) >= self.slot_holds[u])

        self.pump.until(lambda: all(answered(u) or u in self.lost for u in uavs),
                         time.monotonic() + self.RECOVERY_WAIT_S + 30.0)
        refused = {}
        for u in uavs:
            ready = self.slot_ready.get(u)
            if ready is None or not ready.get("ok") or not answered(u):
                refused[u] = (ready or {}).get("reason", f"UAV {u} did not load its new layers")
        return refused

    def uav_kind(self, uav: int):
        """The UAV's device kind with the speed and budget its worker reported in its hello."""
        import dataclasses

        kind = self.kinds[uav]
        h = self.hello.get(uav)
        if h is None:
            return kind
        return dataclasses.replace(kind, mults_per_s=float(h["mults_per_s"]), memory_bytes=int(h["memory_bytes"]))

    def _alive(self) -> list[int]:
        return [u for u in range(self.s.uavs) if u not in self.lost and u in self.slot_positions]

    def _on_hello(self, uav: int) -> None:
        """A UAV said hello again: configure it now, use it from the next slot."""
        if not self.running:
            return  # the first hello, during start-up
        self.joining[uav] = time.monotonic()
        self._configure_joiner(uav)
        self.hooks.worker(uav, "joining", "configured again, in the roster from the next slot")

    def _configure_joiner(self, uav: int) -> None:
        self.configured.pop(uav, None)
        self.swarm.send(uav, self._configure_msg(match_timeout_s=self.REJOIN_MATCH_TIMEOUT_S))

    def _unreached(self, answer: dict) -> list[int]:
        """The living peers a joiner's ``configured`` says it did not reach (-1: unreadable)."""
        from splitinfer.core.wire import WireError, uav_from_key

        keys = answer.get("unmatched") or []
        try:
            peers = {uav_from_key(k) for k in keys if isinstance(k, str)} if isinstance(keys, list) else {-1}
        except WireError:
            peers = {-1}
        return sorted(u for u in peers if u not in self.lost)

    def _admit_joiners(self) -> list[int]:
        """At a slot's start: UAVs configured again since their hello, that reached every peer
        still alive, join the roster."""
        joined = []
        for uav in list(self.joining):
            answer = self.configured.get(uav)
            if answer is None:
                continue  # still loading its net or waiting for its peers
            if not answer.get("ok") and answer.get("reason"):  # it cannot serve: it stays out
                del self.joining[uav]
                self.hooks.worker(uav, "refused", str(answer["reason"])[:200])
                continue
            if not answer.get("ok") and self._unreached(answer):
                self._configure_joiner(uav)  # a living peer it has not reached yet: wait again
                self.hooks.worker(uav, "joining", f"UAV {uav} has not reached UAVs {self._unreached(answer)} "
                                                  "yet; configured again")
                continue
            del self.joining[uav]
            self.lost.discard(uav)
            joined.append(uav)
            self.faults.joined(uav, time.monotonic())
            self.hooks.worker(uav, "ready", "rejoined")
        return joined
