"""The coordinator's events as the page's event log: a :class:`Hooks` object that turns each event
into one small JSON document and appends it to an :class:`EventFeed`.

The page rebuilds everything it shows from the log, read from its start, so a browser that
connects late, or after the run, sees the same state as one that watched from the first event.
Nothing here talks to a worker: what it shows is what the coordinator already knows (the plan,
its predictions, the records of finished requests and the workers' state changes).

Link rates come from the one channel model (:func:`splitinfer.core.plan.rate_fn`) and the
transfers from the cost model's stage chain (:func:`splitinfer.core.latency.stages`), so the page
shows exactly the links and rates the predictions were made with.
"""
from __future__ import annotations

import json
import threading
import time
from typing import Callable

from splitinfer.runtime.hooks import Hooks
from splitinfer.runtime.records import RequestRecord


class EventFeed:
    """An append-only, thread-safe log of JSON events; ``on_append`` is told after each one."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._events: list[str] = []
        self.on_append: Callable[[], None] | None = None
        self.t0 = time.monotonic()

    def append(self, event: dict) -> None:
        event = {"t": round(time.monotonic() - self.t0, 3), **event}
        text = json.dumps(event, separators=(",", ":"))
        with self._lock:
            self._events.append(text)
        if self.on_append is not None:
            self.on_append()

    def since(self, index: int) -> list[str]:
        """Every event from ``index`` on (0: the whole log)."""
        with self._lock:
            return self._events[index:]

    def __len__(self) -> int:
        with self._lock:
            return len(self._events)


def uav_traffic(record: RequestRecord) -> dict[int, list[int]]:
    """What one completed request added to each UAV it touched: [jobs, layers run, bytes sent,
    bytes received], from the hops the workers reported."""
    out: dict[int, list[int]] = {}

    def add(uav, i: int, n: int) -> None:
        out.setdefault(int(uav), [0, 0, 0, 0])[i] += int(n)

    for h in record.hops:
        if h.get("k") == "cpu":
            add(h["uav"], 0, 1)
            add(h["uav"], 1, len(h.get("layers", ())))
        elif h.get("k") == "tx":
            add(h["from"], 2, h.get("bytes_sent", 0))
            add(h["to"], 3, h.get("bytes_received", 0))
    return out


def plan_event(slot: int, state, plan, cost) -> dict:
    """One slot's plan as the page draws it: grid, hot cells, each UAV's cell before and during the
    slot, the radio links the routes use with their rates, and what each UAV holds."""
    from splitinfer.core.latency import stages
    from splitinfer.core.plan import layers_held, memory_use, rate_fn

    grid = state.grid
    rate = rate_fn(state, plan.positions)
    mults = state.mults_per_s()
    links: dict[tuple[int, int], dict] = {}
    requests = []
    for r in state.requests:
        route = tuple(plan.routes[r.request_id])
        for st in stages(state.profile, r.source, route, mults, rate):
            if st.dest is None:
                continue
            key = (st.resource[1], st.dest)
            link = links.setdefault(key, {"from": key[0], "to": key[1], "rate_bps": rate(*key), "transfers": 0,
                                          "bytes": 0})
            link["transfers"] += 1
            link["bytes"] += st.n_bytes
        c = cost.requests.get(r.request_id)
        requests.append({"id": r.request_id, "source": r.source, "route": list(route),
                         "predicted_s": c.predicted_s if c else None})
    held = layers_held(state.uav_ids, plan.routes)
    weights = memory_use(state, plan.routes)
    uavs = {str(u.uav_id): {"device": u.kind.name, "from": u.cell, "cell": plan.positions.get(u.uav_id),
                            "layers": sorted(set(held[u.uav_id])), "weight_bytes": weights[u.uav_id],
                            "budget_bytes": u.kind.memory_bytes} for u in state.uavs}
    return {"type": "planned", "slot": slot, "planner": plan.planner, "decision_s": plan.decision_s,
            "grid": {"rows": grid.rows, "cols": grid.cols, "cell_m": grid.cell_m},
            "hot": list(state.hot_cells), "uavs": uavs, "links": list(links.values()), "requests": requests,
            "violations": [str(v) for v in cost.violations]}


def request_event(rec: RequestRecord) -> dict:
    return {"type": "request", "id": rec.id, "slot": rec.slot, "source": rec.source, "status": rec.status,
            "reason": rec.reason, "measured_s": rec.measured_s, "predicted_s": rec.predicted_s,
            "isolated_s": rec.isolated_s, "route": list(rec.route),
            "uavs": {str(u): v for u, v in uav_traffic(rec).items()} if rec.status == "completed" else {}}


class DashboardHooks(Hooks):
    """The coordinator's events, appended to ``feed`` for the page (see the module docstring)."""

    def __init__(self, feed: EventFeed, n_uavs: int, n_requests: int, devices: list[str], title: str = "") -> None:
        self.feed = feed
        feed.append({"type": "start", "title": title, "uavs": n_uavs, "requests": n_requests,
                     "devices": list(devices)})

    def phase(self, text: str) -> None:
        self.feed.append({"type": "phase", "text": text})

    def worker(self, uav: int, state: str, detail: str = "") -> None:
        self.feed.append({"type": "worker", "uav": uav, "state": state, "detail": detail})

    def slot(self, slot: int, n_slots: int, n_requests: int) -> None:
        self.feed.append({"type": "slot", "slot": slot, "slots": n_slots, "requests": n_requests})

    def planned(self, slot: int, state, plan, cost) -> None:
        self.feed.append(plan_event(slot, state, plan, cost))

    def request(self, record: RequestRecord) -> None:
        self.feed.append(request_event(record))

    # a bench run's progress events (see splitinfer.bench.progress)
    def begin(self, planner: str, repeat: int) -> None:
        self.feed.append({"type": "begin", "planner": planner, "repeat": repeat})

    def total(self, n: int) -> None:
        self.feed.append({"type": "total", "requests": n})

    def grow(self, n: int) -> None:
        self.feed.append({"type": "grow", "requests": n})

    def finished(self, summary: dict | None = None) -> None:
        """The run is over: its summary (completed, failed, rejected samples, ...), if there is one."""
        keep = ("requests", "completed", "failed", "measured_p50_s", "predicted_p50_s", "median_ratio",
                "failure_reasons", "rejected", "rejected_frames", "wall_s", "clock")
        self.feed.append({"type": "end", "summary": {k: summary[k] for k in keep if k in (summary or {})}})
