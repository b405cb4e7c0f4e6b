"""What each event from the swarm does: every worker message goes to the part that owns what it says.

Events come from :class:`splitinfer.runtime.swarm.Swarm` (worker messages, already unsealed and
schema-checked; liveliness; launcher progress) through the event pump. A message of an earlier
session is dropped. Hellos, liveliness and byes go to :class:`~splitinfer.runtime.membership.Membership`,
``configured`` to the handshake, ``slot_ready`` to the slot entry, ``located`` to recovery,
``ready`` (a stage parked on the virtual clock) to its injector, ``pong`` to the workers' clocks;
``failed`` fails its request with the worker's reason. A result counts only from the UAV that
runs the request's last layer and only with the net's output shape, and only once: so every
accepted request ends completed or failed. :class:`Messages` owns this table and nothing else.
"""
from __future__ import annotations


class Messages:
    def __init__(self, swarm, records, assets, dilation, membership, handshake, entry, recovery, virtual, clocks,
                 hooks) -> None:
        self._swarm = swarm  # it counts rejected results
        self._records = records
        self._assets = assets  # the shape of a result's logits
        self._dilation = dilation  # F, for the coordinator's stopwatch
        self._membership = membership
        self._handshake = handshake
        self._entry = entry
        self._recovery = recovery
        self._virtual = virtual
        self._clocks = clocks
        self._hooks = hooks

    def handle(self, ev) -> None:
        if ev.kind == "launcher":  # e.g. the fork server finished its imports
            self._hooks.phase(ev.msg["text"])
            return
        if ev.kind == "alive":
            self._hooks.worker(ev.uav, "alive")
            return
        if ev.kind == "gone":
            self._membership.gone(ev.uav)
            return
        msg = ev.msg
        kind = msg["type"]
        if not self._records.accepts(msg.get("run")):
            return  # a stale message from an earlier run or session
        if kind == "hello":
            self._membership.admit(ev)
        elif kind == "configured":
            self._handshake.answered(ev.uav, msg)
        elif kind == "slot_ready":
            self._entry.answered(ev.uav, msg)
        elif kind == "located":
            self._recovery.located(ev.uav, msg["has"])
        elif kind == "result":
            self._result(msg, ev.payload)
        elif kind == "failed":
            rec = self._records.get(msg["request"])
            if rec is not None and rec.status == "pending" and ev.uav in (rec.source, *rec.route):
                self._records.fail(rec, msg["reason"][:500])
        elif kind == "bye":
            self._membership.said_bye(ev.uav, msg.get("stats", {}))
        elif kind == "ready":  # virtual clock: a request's next stage is ready on that UAV
            self._virtual.stage_ready(msg["request"], float(msg["ready_t"]), ev.uav)
        elif kind == "pong":
            self._clocks.pong(ev.uav, msg.get("n"))
        elif kind == "error":
            self._hooks.phase(f"UAV {ev.uav}: {msg.get('reason')}")

    def _result(self, msg: dict, payload: bytes) -> None:
        from splitinfer.core.wire import WireError, bytes_tensor

        rec = self._records.get(msg["request"])
        if rec is None or rec.status != "pending":
            if rec is not None and rec.status == "completed":
                self._recovery.count("duplicate_results")
            return
        if msg["uav"] != rec.route[-1]:
            self._swarm.reject("result-sender")
            return
        try:
            logits = bytes_tensor(msg["dtype"], tuple(msg["shape"]), payload)
            if tuple(logits.shape) != self._assets.output_shape():
                raise WireError(f"logits of shape {list(logits.shape)}")
        except WireError as exc:
            self._swarm.reject("result-shape")
            self._records.fail(rec, f"UAV {msg['uav']} sent an unreadable result: {exc}")
            return
        self._records.complete(rec, msg, logits, self._dilation.factor)
