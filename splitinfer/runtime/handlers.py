"""The coordinator's message handlers: the event pump and what each worker message does.

Events come from :class:`splitinfer.runtime.swarm.Swarm` (worker messages, already unsealed and
schema-checked; liveliness; exited processes); results complete their request, ``failed``
messages and lost workers fail theirs with a reason, so every accepted request ends completed or
failed. A hello admits its session to the roster unless that UAV is already in it; a result
counts only from the UAV that runs the request's last layer and only with the net's output shape.

:class:`Handlers` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time

from splitinfer.core.errors import UserError


class Handlers:
    """Pump events from the swarm and apply them to the run's state."""

    def _exited(self, uav: int, rc: int, startup: bool) -> None:
        if uav not in self.lost and not self.stopping:
            tail = self.swarm.log_tail(uav)
            if startup:
                raise UserError(f"UAV worker {uav} exited with status {rc} during start-up"
                                + (f": {tail}" if tail else ""))
            self._worker_lost(uav, f"UAV {uav} worker exited with status {rc}")

    def _handle(self, ev) -> None:
        if ev.kind == "launcher":  # e.g. the fork server finished its imports
            self.hooks.phase(ev.msg["text"])
            return
        if ev.kind == "alive":
            self.hooks.worker(ev.uav, "alive")
            return
        if ev.kind == "gone":
            if not self.stopping and ev.uav in self.hello and ev.uav not in self.lost:
                self._worker_lost(ev.uav, f"UAV {ev.uav} left the swarm (liveliness lost)")
            return
        msg = ev.msg
        kind = msg["type"]
        if not self.records.accepts(msg.get("run")):
            return  # a stale message from an earlier run or session
        if kind == "hello":
            self._admit(ev)
        elif kind == "configured":
            self.configured[ev.uav] = msg
        elif kind == "slot_ready":
            self.slot_ready[ev.uav] = msg
        elif kind == "located":
            self._located[ev.uav] = msg["has"]
        elif kind == "result":
            self._result(msg, ev.payload)
        elif kind == "failed":
            rec = self.records.get(msg["request"])
            if rec is not None and rec.status == "pending" and ev.uav in (rec.source, *rec.route):
                self.records.fail(rec, msg["reason"][:500])
        elif kind == "bye":
            self.stats[ev.uav] = msg.get("stats", {})
            self.hooks.worker(ev.uav, "stopped")
        elif kind == "ready":  # virtual clock: a request's next stage is ready on that UAV
            rec = self.records.get(msg["request"])
            if rec is not None and rec.status == "pending":
                self.ready_stage[rec.id] = (float(msg["ready_t"]), ev.uav)
        elif kind == "pong":
            self.pongs.append((ev.uav, msg.get("n"), time.monotonic()))
        elif kind == "error":
            self.hooks.phase(f"UAV {ev.uav}: {msg.get('reason')}")

    def _admit(self, ev) -> None:
        """A hello: the UAV's session joins the roster, unless another session of it is live."""
        uav, msg = ev.uav, ev.msg
        roster = self.swarm.verifier.roster
        if uav in roster and roster[uav] != ev.sid and uav not in self.lost:
            self.swarm.verifier.reject("duplicate-uav")
            self.hooks.phase(f"UAV {uav}: a second worker (pid {msg['pid']}) said hello; ignored")
            return
        roster[uav] = ev.sid
        self.hello[uav] = msg
        self.hooks.worker(uav, "alive", f"pid {msg['pid']} on {msg.get('host')}")
        self._on_hello(uav)

    def _result(self, msg: dict, payload: bytes) -> None:
        from splitinfer.core.wire import WireError, bytes_tensor

        rec = self.records.get(msg["request"])
        if rec is None or rec.status != "pending":
            if rec is not None and rec.status == "completed":
                self.recovery["duplicate_results"] = self.recovery.get("duplicate_results", 0) + 1
            return
        if msg["uav"] != rec.route[-1]:
            self.swarm.verifier.reject("result-sender")
            return
        try:
            logits = bytes_tensor(msg["dtype"], tuple(msg["shape"]), payload)
            if tuple(logits.shape) != self.assets.output_shape():
                raise WireError(f"logits of shape {list(logits.shape)}")
        except WireError as exc:
            self.swarm.verifier.reject("result-shape")
            self.records.fail(rec, f"UAV {msg['uav']} sent an unreadable result: {exc}")
            return
        self.records.complete(rec, msg, logits, self.dilation)
