"""Online placement: slots whose requests are not known ahead (LoadGen issues them when it likes).

The paper's planner sees a slot's requests before the slot starts and plans positions and
every route at once (:mod:`splitinfer.runtime.slots`). Here a request is known only when it
arrives, so the plan splits in two, with the same planners:

1. **Per slot, before its requests**: the planner plans the slot on a *forecast*, the number of
   requests the offered rate makes likely (``per_slot``, spread evenly over the slot and the
   living UAVs), never the real arrivals. Its plan gives the UAVs' positions and the layers each
   UAV loads (the workers enter the slot with them), and its routes become the slot's
   *reservations*: placements the planner chose, queueing behind each other included.
2. **On arrival**: the request takes the unused reservation that finishes it soonest on the
   live queue estimate (:class:`splitinfer.core.latency.QueueTracker`, fed with every request placed
   so far in the slot); when the forecast was short, any reservation, reused. So a route only
   ever uses layers its UAVs hold; what the planner could not foresee (where the requests come
   from, and when) costs latency, and more requests than forecast can break the slot's compute
   cap, which the slot's respect figures show.

A plan the swarm cannot fly (:mod:`planner.evaluation.refusal`, as for the offline slots) is
refused: the UAVs stay where they were and every request that arrives in that slot fails with
the one-line reason. Before the first request is issued a refused slot is skipped; when every
slot of the scenario's count was refused so, nothing was issued and the run is a one-line error.

A slot accepts arrivals for ``slot_s`` (times the dilation F, in wall seconds); then it waits
for its requests to end, since entering the next slot reloads layers. Arrivals meanwhile wait
for the next slot and are captured at its start (LoadGen's latency includes that wait; the
record's, from capture, does not). Once a slot has ended its real requests are scored with
:func:`splitinfer.core.plan.evaluate` (the one cost model): every record's prediction is that.

Arrival sources are drawn from the scenario's seed, apart from the system under test, so every
planner sees the same k-th source. :class:`OnlineSlots` owns, while it runs, the requests not yet
answered to the arrival source (by the source's key).
"""
from __future__ import annotations

import dataclasses
import time
from collections import deque
from typing import Protocol

import numpy as np

from splitinfer.core.errors import UserError
from splitinfer.core.plan import Request, RequestCost, SlotPlan, SwarmState, UavState, evaluate, rate_fn
from splitinfer.runtime.slots import planned


class Arrivals(Protocol):
    """Where online requests come from (e.g. :class:`splitinfer.bench.loadgen.LoadGenArrivals`)."""

    def start(self, dilation: float) -> None: ...  # the swarm is ready: begin issuing
    def poll(self) -> list[tuple[int, int]]: ...  # (key, image index) issued since the last poll
    def complete(self, key: int, record) -> None: ...  # the request ended (completed or failed)
    def finished(self) -> bool: ...  # nothing more will be issued, and every request was answered


#: how long the loop waits for a worker event before it looks for arrivals again (wall seconds)
POLL_S = 0.002


def forecast(slot: int, alive: list[int], per_slot: float, slot_s: float) -> tuple[Request, ...]:
    """The requests a slot is planned on: ``per_slot`` of them (at least one), evenly spread."""
    n = max(1, int(round(per_slot)))
    return tuple(Request(-(k + 1), alive[k % len(alive)], slot, k * slot_s / n, 0) for k in range(n))


def soonest(queues, reservations: list[tuple[int, ...]], options, source: int, ready: float, rates, e) -> int:
    """The reservation that would finish a request from ``source`` ready at ``ready`` first,
    behind the requests placed so far (the tracker is read, not changed)."""
    def finish(route) -> float:
        holder, t = source, ready
        for j, u in enumerate(route, start=1):
            t = queues.finish(holder, t, u, j, rates, e[u])
            holder = u
        return t

    return min(options, key=lambda k: (finish(reservations[k]), k))


class OnlineSlots:
    """Slots planned ahead for positions, requests placed as they arrive."""

    def __init__(self, pump, membership, entry, records, assets, dilation, clocks, capture, wall, hooks) -> None:
        self._pump = pump
        self._membership = membership
        self._entry = entry
        self._records = records
        self._assets = assets
        self._dilation = dilation
        self._clocks = clocks  # measured for --time-dilation auto
        self._capture = capture
        self._wall = wall  # how long a slot's requests may take
        self._hooks = hooks
        self._scenario = None  # of the run going on
        self._keys: dict[int, int] = {}  # request id -> the arrival source's key, until answered

    def run(self, scenario, planner, workload, arrivals: Arrivals, per_slot: float) -> list[float]:
        """Slots until ``arrivals`` has finished and every request was answered; when each slot
        started, in seconds after the first."""
        from planner.evaluation.refusal import refusal
        from splitinfer.core.latency import QueueTracker

        s = self._scenario = scenario
        records, membership, hooks = self._records, self._membership, self._hooks
        f0 = None
        positions = dict(workload.start_cells)
        rng = np.random.default_rng([s.seed, 29])  # the k-th arrival's camera UAV, the same for every planner
        waiting: deque = deque()  # (key, image, source) issued, not yet in a slot
        self._keys = {}
        next_id = 0
        t = 0
        starts = []
        base = time.monotonic()
        while True:
            self._take_arrivals(arrivals, waiting, rng, f0)
            if f0 is not None and arrivals.finished() and not waiting and not self._keys:
                return starts
            starts.append(round(time.monotonic() - base, 4))
            membership.admit_joiners()
            alive = membership.alive()
            if not alive:
                for key, image, src in waiting:
                    rec = records.add(Request(next_id, src, t, 0.0, image), t, None, None, self._assets.label(image))
                    self._keys[rec.id] = key
                    records.fail(rec, f"slot {t + 1}: no UAV left in the swarm")
                    next_id += 1
                waiting.clear()
                self._answer(arrivals)
                t += 1
                continue
            uavs = tuple(UavState(u, membership.kind(u), positions[u]) for u in alive)
            hooks.slot(t, s.slots, len(waiting))
            ahead = SwarmState(s, self._assets.profile, t, uavs, tuple(workload.hot_cells),
                               forecast(t, alive, per_slot, s.slot_s))
            plan = planned(planner, s, ahead, t, hooks)
            why = refusal(ahead, plan)
            if why is not None:  # the swarm cannot fly it: what arrives in the slot fails, the run goes on
                n = len(ahead.requests)
                no_route = f"slot {t + 1}: plan refused: {why} (planned on its forecast: requests -1 to -{n})"
                hooks.phase(no_route)
                records.refuse(t, why.kind, no_route)
                if f0 is None:  # nothing issued yet: the next slot is planned before any request is accepted
                    if t + 1 >= s.slots:
                        raise UserError(f"planner {planner.name}'s plans for the first {t + 1} slots were refused, "
                                        f"so no request was issued; the last: {why}")
                    t += 1
                    continue
                reservations = []
            else:
                if f0 is None:  # --time-dilation auto: from the first planned stages, before any query
                    self._dilation.choose(ahead, plan, s.clock, self._clocks)
                refused = self._entry.enter(t, plan, ahead.requests, s, self._dilation.factor)
                if f0 is None:
                    f0 = self._dilation.factor
                    arrivals.start(f0)
                blocked = set(refused) | membership.lost
                reservations = [r for r in plan.routes.values() if not blocked & set(r)]
                no_route = f"slot {t + 1}: every planned route crosses a UAV that refused the slot or left"
            flown = plan.positions if why is None else {u: positions[u] for u in alive}
            rates, e = rate_fn(ahead, flown), ahead.mults_per_s()
            queues = QueueTracker(self._assets.profile, alive)
            used: set[int] = set()
            real: list[Request] = []
            routes: dict[int, tuple[int, ...]] = {}
            place_s = 0.0
            start = time.monotonic()
            end = start + s.slot_s * f0
            while True:
                now = time.monotonic()
                while waiting and now < end:
                    key, image, src = waiting.popleft()
                    src = src if src in alive else alive[0]
                    req = Request(next_id, src, t, (now - start) / f0, image)
                    next_id += 1
                    t0 = time.perf_counter()
                    rec = self._place(req, reservations, used, queues, rates, e, flown, t, no_route)
                    place_s += time.perf_counter() - t0
                    self._keys[req.request_id] = key
                    if rec.status == "pending":
                        real.append(req)
                        routes[req.request_id] = tuple(rec.route)
                        rec.issued_s = req.offset_s
                        self._capture.capture(rec)
                self._answer(arrivals)
                if now >= end:
                    break
                self._pump.wait(min(POLL_S, end - now))
                self._take_arrivals(arrivals, waiting, rng, f0)
            self._drain(arrivals, waiting, rng, f0, [r.request_id for r in real])
            if why is None:  # a refused plan was not flown: the UAVs stay where they were
                self._score(ahead, plan, real, routes, place_s)
                positions.update(plan.positions)
            t += 1

    def _take_arrivals(self, arrivals: Arrivals, waiting: deque, rng, started) -> None:
        if started is None:
            return
        for key, image in arrivals.poll():
            waiting.append((key, image % max(len(self._assets.images), 1),
                            int(rng.integers(0, self._scenario.uavs))))

    def _place(self, req: Request, reservations, used: set, queues, rates, e, positions, t: int, no_route: str):
        """The request's record, with the reservation it takes (or failed with ``no_route``: none is usable)."""
        label = self._assets.label(req.image)
        if not reservations:
            rec = self._records.add(req, t, None, None, label)
            self._records.fail(rec, no_route)
            return rec
        options = [k for k in range(len(reservations)) if k not in used] or range(len(reservations))
        k = soonest(queues, reservations, options, req.source, req.offset_s, rates, e)
        used.add(k)
        route = reservations[k]
        holder, ready = req.source, req.offset_s
        for j, u in enumerate(route, start=1):
            ready = queues.place(holder, ready, u, j, rates, e[u])
            holder = u
        estimate = RequestCost(req.request_id, 0.0, ready - req.offset_s, 0)  # replaced once the slot is scored
        return self._records.add(req, t, SlotPlan(dict(positions), {req.request_id: route}), estimate, label)

    def _drain(self, arrivals: Arrivals, waiting: deque, rng, f: float, ids: list[int]) -> None:
        """Wait for the slot's requests to end (bounded); arrivals meanwhile wait for the next slot."""
        records = self._records
        longest = max((records[i].predicted_s for i in ids), default=0.0)
        deadline = time.monotonic() + self._wall.limit_s(longest)
        while any(records[i].status == "pending" for i in ids) and time.monotonic() < deadline:
            self._pump.wait(POLL_S)
            self._take_arrivals(arrivals, waiting, rng, f)
            self._answer(arrivals)
        for i in ids:
            if records[i].status == "pending":
                records.fail(records[i], f"timeout: no decision within {self._wall.limit_s(longest):.1f} s "
                                         "after the slot's last arrival")
        self._answer(arrivals)

    def _answer(self, arrivals: Arrivals) -> None:
        """Tell the arrival source about every request that ended since the last call."""
        for rid in [i for i in self._keys if self._records[i].status != "pending"]:
            arrivals.complete(self._keys.pop(rid), self._records[rid])

    def _score(self, ahead: SwarmState, plan: SlotPlan, real: list[Request], routes: dict, place_s: float) -> None:
        """The slot as it ran (its real requests, captured when they were): predictions from the
        one cost model, and the slot's state and plan for the respect and decision figures."""
        state = dataclasses.replace(ahead, requests=tuple(real))
        ran = SlotPlan(dict(plan.positions), dict(routes), plan.planner, plan.decision_s + place_s,
                       {**plan.info, "online": True, "forecast_requests": len(ahead.requests),
                        "placement_s": place_s})
        cost = evaluate(state, ran)
        for r in real:
            c = cost.requests.get(r.request_id)
            if c is not None:
                rec = self._records[r.request_id]
                rec.predicted_s, rec.isolated_s, rec.predicted_bytes = c.predicted_s, c.isolated_s, c.shared_bytes
        self._records.log_slot(state, ran, self._entry.answers())
