"""The coordinator's event pump: the one place it waits, and so the one place events arrive.

Every part that waits for the workers (for hellos, answers, results, a stage to be ready) waits
here, with :meth:`EventPump.until`. Each wait takes at most one event from the swarm (a worker's
message, a liveliness change, a launcher's progress) and gives it to the handler, reports every
worker process that has ended, ticks the fault plan, and, outside start-up, lets the idle work
run (recovering the requests of lost UAVs). :class:`EventPump` owns none of what the events
change: its consumers are given to :meth:`EventPump.connect` once the parts exist.
"""
from __future__ import annotations

import time
from typing import Callable


class EventPump:
    def __init__(self, swarm, faults) -> None:
        self._swarm = swarm
        self._faults = faults
        self._handle: Callable = lambda ev: None
        self._exited: Callable = lambda uav, status, startup: None
        self._idle: Callable = lambda: None

    def connect(self, handle: Callable, exited: Callable, idle: Callable) -> None:
        """``handle(event)`` takes each event; ``exited(uav, status, startup)`` hears of each worker
        process that has ended (``startup``: while the swarm starts); ``idle()`` runs after every
        wait outside start-up."""
        self._handle, self._exited, self._idle = handle, exited, idle

    def wait(self, timeout: float, startup: bool = False) -> None:
        """Wait up to ``timeout`` seconds for one event, and do what follows every wait."""
        ev = self._swarm.next_event(timeout)
        if ev is not None:
            self._handle(ev)
        for uav, status in self._swarm.exited().items():
            self._exited(uav, status, startup)
        self._faults.tick()
        if not startup:
            self._idle()

    def until(self, cond: Callable[[], bool], deadline: float, startup: bool = False) -> None:
        """Wait until ``cond()`` holds or the monotonic clock passes ``deadline``."""
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.wait(min(left, 0.1), startup)
