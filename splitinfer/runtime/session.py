"""A session's records: what the coordinator knows of each request it accepted.

:class:`SessionRecords` owns, for the session now running: its run id (beside the swarm's, which
messages may carry too), every request's :class:`~splitinfer.runtime.records.RequestRecord`,
the logits of those completed, when each capture was sent and the modeled time it carried, each
slot as planned with the workers' answers to it (or why its plan was refused), and per UAV the
most memory any slot accounted.
A record ends here only, completed or failed, and the hooks hear of it. :meth:`renew` starts
the next session: a fresh run id and nothing recorded.
"""
from __future__ import annotations

import secrets
import time
from typing import Any, Iterable

from splitinfer.runtime.records import RequestRecord, note_memory


class SessionRecords:
    """Records of the running session, by request id (``records[i]``, ``records.get(i)``)."""

    def __init__(self, hooks) -> None:
        self._hooks = hooks
        self._swarm_run = secrets.token_hex(6)  # the swarm's: its liveliness token and every seal
        self._run_id = self._swarm_run  # the first session runs under it
        self._clear()

    def _clear(self) -> None:
        self._records: dict[int, RequestRecord] = {}
        self._logits: dict[int, Any] = {}
        self._sent: dict[int, tuple[float, float | None]] = {}  # request -> (when sent, modeled capture time)
        self._slots: list[tuple] = []  # per slot: (SwarmState, SlotPlan, {uav: slot_ready reply})
        self._memory: dict[int, dict] = {}  # per UAV, the most any slot accounted / really held
        self._refused: list[dict] = []  # per slot whose plan was refused: slot, kind, reason

    def renew(self) -> None:
        """The next session: a fresh run id (which resets the workers), nothing recorded."""
        self._run_id = secrets.token_hex(6)
        self._clear()

    @property
    def run_id(self) -> str:
        return self._run_id

    @property
    def swarm_run(self) -> str:
        return self._swarm_run

    def accepts(self, run: str | None) -> bool:
        """A message of this session or of the swarm's run (not a stale one of an earlier session)."""
        return run in (None, self._run_id, self._swarm_run)

    # --- the records ---------------------------------------------------------------------------

    def __getitem__(self, rid: int) -> RequestRecord:
        return self._records[rid]

    def get(self, rid: int) -> RequestRecord | None:
        return self._records.get(rid)

    def values(self):
        return self._records.values()

    def add(self, r, slot: int, plan, cost, label: int | None) -> RequestRecord:
        """The record of request ``r`` of ``slot``, routed by ``plan`` with the prediction ``cost``
        (both None: it fails before being planned)."""
        rec = self._records[r.request_id] = RequestRecord(
            id=r.request_id, slot=slot, source=r.source, image=r.image,
            route=list(plan.routes[r.request_id]) if plan else [], positions=dict(plan.positions) if plan else {},
            predicted_s=cost.predicted_s if cost else 0.0, isolated_s=cost.isolated_s if cost else 0.0,
            predicted_bytes=cost.shared_bytes if cost else 0, label=label)
        return rec

    def of_slot(self, slot: int | None) -> list[RequestRecord]:
        return [r for r in self._records.values() if r.slot == slot]

    def ended(self, ids: Iterable[int]) -> bool:
        """Every one of ``ids`` completed or failed."""
        return all(self._records[i].status != "pending" for i in ids)

    def fail(self, rec: RequestRecord, reason: str) -> None:
        rec.status = "failed"
        rec.reason = reason
        self._hooks.request(rec)

    def complete(self, rec: RequestRecord, msg: dict, logits, dilation: float) -> None:
        """``rec`` completed with the result ``msg`` (its logits already checked)."""
        rec.status = "completed"
        rec.measured_s = float(msg["decision_t"]) - float(msg["capture_t"])
        sent = self._sent.get(rec.id)
        # the coordinator's own stopwatch, capture command sent to decision received (emulated
        # seconds); none for a request captured at a modeled time (the virtual clock)
        rec.e2e_s = (time.monotonic() - sent[0]) / dilation if sent is not None and sent[1] is None else None
        rec.hops = list(msg.get("hops", []))
        txs = [h for h in rec.hops if h.get("k") == "tx"]
        rec.bytes_sent = [int(h.get("bytes_sent", 0)) for h in txs]
        rec.bytes_received = [int(h.get("bytes_received", 0)) for h in txs]
        rec.decided = int(msg["decided"])
        self._logits[rec.id] = logits
        self._hooks.request(rec)

    # --- captures ------------------------------------------------------------------------------

    def captured(self, rid: int, capture_t: float | None) -> None:
        """Request ``rid``'s capture was sent now (``capture_t``: the modeled time it carried)."""
        self._sent[rid] = (time.monotonic(), capture_t)

    def was_captured(self, rid: int) -> bool:
        return rid in self._sent

    def capture_t(self, rid: int) -> float | None:
        """The modeled capture time request ``rid`` was first sent with (None: the wall clock's)."""
        return self._sent[rid][1]

    # --- slots and memory ----------------------------------------------------------------------

    def log_slot(self, state, plan, answers: dict) -> None:
        self._slots.append((state, plan, dict(answers)))

    def refuse(self, slot: int, kind: str, reason: str) -> None:
        """Slot ``slot``'s plan was refused (``kind``: which constraint, :mod:`planner.evaluation.refusal`)."""
        self._refused.append({"slot": slot, "kind": kind, "reason": reason})

    def refused(self) -> dict:
        """The refused plans: how many, how many per kind, and each slot's reason."""
        by_kind: dict[str, int] = {}
        for r in self._refused:
            by_kind[r["kind"]] = by_kind.get(r["kind"], 0) + 1
        return {"count": len(self._refused), "by_kind": by_kind, "slots": list(self._refused)}

    def note_memory(self, uav: int, ready: dict) -> None:
        note_memory(self._memory, uav, ready)

    # --- the session's outcome -----------------------------------------------------------------

    def finish(self, scenario, images: list) -> list[RequestRecord]:
        """Every record in id order, checked against the unsplit model, its overruns counted."""
        from splitinfer.runtime.reference import check_reference

        check_reference(scenario, self._records.values(), images, self._logits)
        records = [self._records[k] for k in sorted(self._records)]
        for r in records:
            r.overruns = sum(h.get("overruns", 0) for h in r.hops if h.get("k") == "cpu")
        return records

    def memory(self) -> dict:
        return {str(u): m for u, m in sorted(self._memory.items())}

    def slots(self) -> list:
        """(SwarmState, SlotPlan) per slot, as planned."""
        return [(state, plan) for state, plan, _ in self._slots]

    def ready(self) -> list:
        """Per slot: each UAV's held and freshly loaded layers, and whether it was ready."""
        return [{str(u): {k: m.get(k) for k in ("hold", "fresh", "ok")} for u, m in sorted(r.items())}
                for _, _, r in self._slots]
