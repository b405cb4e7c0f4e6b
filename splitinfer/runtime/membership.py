"""Who is in the swarm: hellos, the roster, losses, rejoins and the goodbyes.

Workers say hello (each as the device kind the scenario gives it) and their control publishers
match before anything is sent to them. A UAV is lost when its liveliness token goes (a killed
process is seen in milliseconds, a frozen one when its link lease runs out) or its process exits:
it leaves the roster at once (its session is no longer accepted) and every listener given to
:meth:`Membership.on_lost` hears of it (recovery of its requests, the virtual clock's parked
stages). A UAV that says hello again (a frozen one after it thawed, or a new process) is
configured again and used from the next slot once it reached every peer still alive: a peer
lost while the joiner waited for it does not keep it out; a living one it has not reached yet
gets it configured again (another bounded wait) at the next slot. At the end each worker gets
``stop`` and answers ``bye`` with its counters.

:class:`Membership` owns each UAV's hello, the lost set, the rejoining UAVs, the byes' counters
and whether the swarm is stopping; the roster of admitted sessions is the swarm's
(:meth:`~splitinfer.runtime.swarm.Swarm.sessions`), and this is its one writer.
"""
from __future__ import annotations

import time
from typing import Callable

from splitinfer.core.errors import UserError
from splitinfer.core.messages import encode_msg


class Membership:
    #: how long a (re)joining worker waits for its peers before it answers; one that has not
    #: reached a living peer by then is configured again at the next slot
    REJOIN_MATCH_TIMEOUT_S = 10.0

    def __init__(self, swarm, pump, handshake, faults, hooks, kinds: list) -> None:
        self._swarm = swarm
        self._pump = pump
        self._handshake = handshake  # configures a joiner, holds its answer
        self._faults = faults
        self._hooks = hooks
        self._kinds = kinds  # per UAV, the device kind the scenario gives it
        self._hello: dict[int, dict] = {}
        self._stats: dict[int, dict] = {}  # uav -> the counters its bye carried
        self._lost: set[int] = set()
        self._joining: dict[int, float] = {}  # uav -> when its hello came (configured again)
        self._listeners: list[Callable[[int, str], None]] = []
        self._serving = False  # past start-up: a hello now is a (re)join
        self._stopping = False

    # --- what others ask -----------------------------------------------------------------------

    @property
    def lost(self) -> frozenset[int]:
        """UAVs out of the roster now (lost, or not joined yet)."""
        return frozenset(self._lost)

    @property
    def joining(self) -> dict[int, float]:
        """UAVs configured again since their hello, not in the roster yet."""
        return dict(self._joining)

    @property
    def stopping(self) -> bool:
        return self._stopping

    def alive(self) -> list[int]:
        return [u for u in range(len(self._kinds)) if u not in self._lost]

    def is_lost(self, uav: int) -> bool:
        return uav in self._lost

    def roster(self) -> dict[str, str]:
        """UAV -> its live session id, for every UAV in the swarm now (workers accept only these)."""
        sids = self._swarm.sessions()
        return {str(u): sids[u] for u in sorted(sids) if u >= 0 and u not in self._lost}

    def kind(self, uav: int):
        """The UAV's device kind with the speed and budget its worker reported in its hello."""
        import dataclasses

        kind = self._kinds[uav]
        h = self._hello.get(uav)
        if h is None:
            return kind
        return dataclasses.replace(kind, mults_per_s=float(h["mults_per_s"]), memory_bytes=int(h["memory_bytes"]))

    def facts(self) -> dict:
        """Per UAV that said hello: its device, process id, host and memory budget."""
        return {str(u): {k: h.get(k) for k in ("device", "pid", "host", "memory_bytes")}
                for u, h in sorted(self._hello.items())}

    def stats(self) -> dict[int, dict]:
        """The counters each worker's bye carried."""
        return dict(self._stats)

    def rejections(self) -> dict[str, int]:
        """Samples rejected by reason, the coordinator's and every worker's that said bye."""
        from collections import Counter

        total = Counter(self._swarm.rejections.to_json())
        for st in self._stats.values():
            total.update({k: int(v) for k, v in (st.get("rejected") or {}).items() if isinstance(v, int)})
        return dict(sorted(total.items()))

    # --- start-up and the end ------------------------------------------------------------------

    def on_lost(self, listener: Callable[[int, str], None]) -> None:
        """``listener(uav, reason)`` is called for every UAV lost from now on."""
        self._listeners.append(listener)

    def hold_back(self, uavs: set[int]) -> None:
        """UAVs not started with the swarm: they join mid-run (``--fault join:UAV@S``)."""
        self._lost |= uavs

    def serve(self) -> None:
        """Start-up is over: a hello from now on is a (re)join."""
        self._serving = True

    def wait_hellos(self, deadline: float, timeout_s: float) -> None:
        """Every UAV not held back says hello as its device kind, and its control publisher matches."""
        expected = self.alive()  # not those joining later
        self._pump.until(lambda: all(u in self._hello for u in expected), deadline, startup=True)
        if not all(u in self._hello for u in expected):
            missing = sorted(set(expected) - set(self._hello))
            raise UserError(f"UAV worker(s) {missing} did not join within {timeout_s:.0f} s")
        for uav, h in sorted(self._hello.items()):
            kind = self._kinds[uav].name
            if h.get("device") != kind:
                raise UserError(f"UAV {uav} joined as {h.get('device')}, the scenario has it as {kind}")
        # control publishers must match before anything is put on them
        pending = set(expected)
        while pending and time.monotonic() < deadline:
            pending = {u for u in pending if not self._swarm.matched(u)}
            if pending:
                self._pump.wait(0.01)
        if pending:
            raise UserError(f"UAV worker(s) {sorted(pending)} never subscribed to their control key")

    def stop_workers(self, run_id: str) -> None:
        """Every living worker is asked to stop and says bye (bounded); then its process ends."""
        self._stopping = True
        live = [u for u in self.alive() if u in self._hello]
        for u in live:
            try:
                self._swarm.send(u, encode_msg("stop", run=run_id))
            except Exception:
                pass
        self._pump.until(lambda: all(u in self._stats for u in live), time.monotonic() + 5.0)
        self._swarm.stop_processes()

    def said_bye(self, uav: int, stats: dict) -> None:
        self._stats[uav] = stats
        self._hooks.worker(uav, "stopped")

    # --- hellos, losses, rejoins ---------------------------------------------------------------

    def admit(self, ev) -> None:
        """A hello: the UAV's session joins the roster, unless another session of it is live."""
        uav, msg = ev.uav, ev.msg
        roster = self._swarm.sessions()
        if uav in roster and roster[uav] != ev.sid and uav not in self._lost:
            self._swarm.reject("duplicate-uav")
            self._hooks.phase(f"UAV {uav}: a second worker (pid {msg['pid']}) said hello; ignored")
            return
        self._swarm.admit_session(uav, ev.sid)
        self._hello[uav] = msg
        self._hooks.worker(uav, "alive", f"pid {msg['pid']} on {msg.get('host')}")
        self.on_hello(uav)

    def on_hello(self, uav: int) -> None:
        """A UAV said hello again: configure it now, use it from the next slot."""
        if not self._serving:
            return  # the first hello, during start-up
        self._joining[uav] = time.monotonic()
        self._configure_joiner(uav)
        self._hooks.worker(uav, "joining", "configured again, in the roster from the next slot")

    def gone(self, uav: int) -> None:
        """UAV ``uav``'s liveliness token went."""
        if not self._stopping and uav in self._hello and uav not in self._lost:
            self.worker_lost(uav, f"UAV {uav} left the swarm (liveliness lost)")

    def exited(self, uav: int, status: int, startup: bool) -> None:
        """UAV ``uav``'s worker process ended: lost, or (during start-up) the start-up fails."""
        if uav in self._lost or self._stopping:
            return
        tail = self._swarm.log_tail(uav)
        if startup:
            raise UserError(f"UAV worker {uav} exited with status {status} during start-up"
                            + (f": {tail}" if tail else ""))
        self.worker_lost(uav, f"UAV {uav} worker exited with status {status}")

    def worker_lost(self, uav: int, reason: str) -> None:
        """The roster shrinks now; the listeners hear of it (recovery runs when the pump is free)."""
        self._lost.add(uav)
        self._joining.pop(uav, None)
        self._swarm.drop_session(uav)
        self._hooks.worker(uav, "gone", reason)
        self._faults.lost(uav, time.monotonic())
        for listener in self._listeners:
            listener(uav, reason)

    def _configure_joiner(self, uav: int) -> None:
        self._handshake.configure_one(uav, self.roster(), self.REJOIN_MATCH_TIMEOUT_S)

    def _unreached(self, answer: dict) -> list[int]:
        """The living peers a joiner's ``configured`` says it did not reach (-1: unreadable)."""
        from splitinfer.core.keys import uav_from_key
        from splitinfer.core.wire import WireError

        keys = answer.get("unmatched") or []
        try:
            peers = {uav_from_key(k) for k in keys if isinstance(k, str)} if isinstance(keys, list) else {-1}
        except WireError:
            peers = {-1}
        return sorted(u for u in peers if u not in self._lost)

    def admit_joiners(self) -> list[int]:
        """At a slot's start: UAVs configured again since their hello, that reached every peer
        still alive, join the roster."""
        joined = []
        for uav in list(self._joining):
            answer = self._handshake.answer(uav)
            if answer is None:
                continue  # still loading its net or waiting for its peers
            if not answer.get("ok") and answer.get("reason"):  # it cannot serve: it stays out
                del self._joining[uav]
                self._hooks.worker(uav, "refused", str(answer["reason"])[:200])
                continue
            if not answer.get("ok") and self._unreached(answer):
                self._configure_joiner(uav)  # a living peer it has not reached yet: wait again
                self._hooks.worker(uav, "joining", f"UAV {uav} has not reached UAVs {self._unreached(answer)} "
                                                   "yet; configured again")
                continue
            del self._joining[uav]
            self._lost.discard(uav)
            joined.append(uav)
            self._faults.joined(uav, time.monotonic())
            self._hooks.worker(uav, "ready", "rejoined")
        return joined
