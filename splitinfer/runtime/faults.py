"""Fault injection for users: ``launch --fault kill:UAV@S``, ``freeze:UAV@S+D``, ``join:UAV@S``.

Times are seconds after the first slot starts. ``kill`` sends SIGKILL to the UAV's worker;
``freeze`` sends SIGSTOP, then SIGCONT D seconds later; ``join`` starts the UAV's worker (a UAV
whose first fault is a join is not started with the others, so it joins a running swarm; after
a kill it is a restart, started once the killed process is reaped; a UAV whose worker still
runs is not started twice). Faults are a hook object the coordinator's event pump ticks, like the
progress hooks; :meth:`FaultPlan.summary` says what was injected and when the coordinator
noticed (time to detect), or when a joining UAV was in the roster.
"""
from __future__ import annotations

import os
import re
import signal
import statistics
import time
from dataclasses import dataclass
from typing import Callable

from splitinfer.core.errors import UserError

_FORMS = {"kill": r"kill:(\d+)@([0-9.]+)", "freeze": r"freeze:(\d+)@([0-9.]+)\+([0-9.]+)",
          "join": r"join:(\d+)@([0-9.]+)"}


@dataclass
class Fault:
    kind: str
    uav: int
    at_s: float
    duration_s: float = 0.0
    injected_s: float | None = None  # seconds after the first slot started
    detected_s: float | None = None  # lost (kill, freeze) or in the roster (join)
    thawed: bool = False
    note: str = ""  # e.g. why a kill had nothing to detect

    @property
    def text(self) -> str:
        tail = f"+{self.duration_s:g}" if self.kind == "freeze" else ""
        return f"{self.kind}:{self.uav}@{self.at_s:g}{tail}"

    def to_json(self) -> dict:
        detect = (None if self.detected_s is None or self.injected_s is None
                  else round(self.detected_s - self.injected_s, 4))
        out = {"fault": self.text, "injected_s": self.injected_s, "detected_s": self.detected_s,
               "time_to_detect_s" if self.kind != "join" else "time_to_join_s": detect}
        if self.note:
            out["note"] = self.note
        return out


def parse_fault(text: str, n_uavs: int) -> Fault:
    """One ``--fault`` value; a one-line error for anything else."""
    for kind, form in _FORMS.items():
        m = re.fullmatch(form, text.strip())
        if m:
            uav, at = int(m.group(1)), float(m.group(2))
            if uav >= n_uavs:
                raise UserError(f"--fault {text}: UAV {uav} is not in a swarm of {n_uavs} (0 .. {n_uavs - 1})")
            return Fault(kind, uav, at, float(m.group(3)) if kind == "freeze" else 0.0)
    raise UserError(f"--fault {text!r}: expected kill:UAV@SECONDS, freeze:UAV@SECONDS+DURATION or join:UAV@SECONDS")


class FaultPlan:
    """The run's faults; ``tick`` injects those due. ``spawn(uav)`` starts a UAV's worker and
    ``pid(uav)`` gives its process id (None: not running)."""

    #: a join waits this long for the UAV's killed process to be reaped before it gives up
    JOIN_WAIT_S = 5.0

    def __init__(self, faults: list[Fault] | None = None) -> None:
        self.faults = sorted(faults or [], key=lambda f: f.at_s)
        self.t0: float | None = None
        self.spawn: Callable[[int], None] | None = None
        self.pid: Callable[[int], int | None] | None = None

    def held_back(self) -> set[int]:
        """UAVs whose first fault is a join: not started with the swarm."""
        first: dict[int, str] = {}
        for f in self.faults:
            first.setdefault(f.uav, f.kind)
        return {u for u, k in first.items() if k == "join"}

    def begin(self, spawn, pid, in_roster=lambda uav: True) -> None:
        self.t0 = time.monotonic()
        self.spawn, self.pid, self.in_roster = spawn, pid, in_roster

    def _now(self, t: float) -> float:
        return round(t - self.t0, 4)

    def tick(self) -> None:
        if self.t0 is None:
            return
        now = time.monotonic() - self.t0
        for f in self.faults:
            if f.injected_s is None and now >= f.at_s and self._inject(f, now - f.at_s):
                f.injected_s = round(now, 4)
            if f.kind == "freeze" and f.injected_s is not None and not f.thawed and now >= f.at_s + f.duration_s:
                f.thawed = True
                self._signal(f.uav, signal.SIGCONT)

    def _inject(self, f: Fault, late_s: float) -> bool:
        """Inject ``f`` now; False: not yet (a restart whose killed process is not reaped yet)."""
        if f.kind == "join":
            if self.pid(f.uav) is None:
                self.spawn(f.uav)
                return True
            if self.in_roster(f.uav) or late_s >= self.JOIN_WAIT_S:
                f.note = f"UAV {f.uav}'s worker was still running: nothing started"
                return True
            return False  # killed a moment ago: start it again once its process is gone
        if not self.in_roster(f.uav):
            f.note = "the UAV was not in the roster (not started yet, or still starting): nothing to detect"
        self._signal(f.uav, signal.SIGKILL if f.kind == "kill" else signal.SIGSTOP)
        return True

    def _signal(self, uav: int, sig: int) -> None:
        pid = self.pid(uav)
        if pid is not None:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def lost(self, uav: int, at: float) -> None:
        if self.t0 is None:
            return
        for f in reversed(self.faults):  # the latest fault on that UAV is the one noticed
            if f.uav == uav and f.kind in ("kill", "freeze") and f.injected_s is not None:
                if f.detected_s is None and not f.note:
                    f.detected_s = self._now(at)
                return

    def joined(self, uav: int, at: float) -> None:
        if self.t0 is None:
            return
        for f in self.faults:
            if f.uav == uav and f.injected_s is not None and f.detected_s is None and not f.note:
                if f.kind == "join" or (f.kind == "freeze" and f.thawed):
                    if f.kind == "join":
                        f.detected_s = self._now(at)
                    return

    def stop(self) -> None:
        """Thaw anything still frozen, so it can be stopped."""
        for f in self.faults:
            if f.kind == "freeze" and f.injected_s is not None and not f.thawed:
                f.thawed = True
                self._signal(f.uav, signal.SIGCONT)

    def summary(self) -> dict:
        """What was injected; ``detected`` counts kills and freezes the coordinator noticed, of
        the ``detectable`` ones (their UAV was in the roster when hit); ``joined`` counts joins and
        restarts whose UAV was back in the roster before the run ended, of ``joins`` started."""
        took = {kind: [f.detected_s - f.injected_s for f in self.faults if (f.kind == "join") == (kind == "join")
                       and f.detected_s is not None and f.injected_s is not None] for kind in ("detect", "join")}
        median = {k: round(statistics.median(v), 4) if v else None for k, v in took.items()}
        hits = [f for f in self.faults if f.kind != "join" and f.injected_s is not None]
        return {"injected": sum(f.injected_s is not None for f in self.faults),
                "nothing_to_detect": sum(bool(f.note) for f in hits),
                "detectable": sum(not f.note for f in hits),
                "detected": len(took["detect"]),
                "median_time_to_detect_s": median["detect"],
                "joins": sum(f.kind == "join" and f.injected_s is not None and not f.note for f in self.faults),
                "joined": len(took["join"]),
                "median_time_to_join_s": median["join"],
                "faults": [f.to_json() for f in self.faults]}
