"""A worker's watch on the process that started it, from its first line of Python to its last.

``launch`` (or its fork server) gives its workers its pid. When that process is gone (SIGKILL, a
crash while it was still spawning) a worker must not linger. A worker still starting (importing
torch takes seconds, a minute on a loaded host; no Zenoh session yet) removes the launch's log
folder and the Zenoh segments nobody maps any more, and exits at once. Once it serves, it says
so (:meth:`ParentWatch.serving`) and the watch asks it to stop instead: its session closes
first, then :func:`devices.worker.main` does the same clean-up.

One watch per process (:func:`start` is idempotent); ``splitinfer worker`` starts it before it
imports anything heavy.
"""
from __future__ import annotations

import os
import threading
from typing import Callable

from devices import cleanup  # imported now: the watch never imports while torch is being imported

#: how often the watch looks at its parent
POLL_S = 0.1


class ParentWatch:
    def __init__(self, parent_pid: int, log_dir: str | None) -> None:
        self.parent_pid = parent_pid
        self.log_dir = log_dir
        self.gone = threading.Event()
        self._on_gone: Callable[[str], None] | None = None  # None: still starting, exit at once
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="parent-watch", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def serving(self, on_gone: Callable[[str], None]) -> None:
        """From now on a gone parent calls ``on_gone(reason)`` (a clean stop) instead of exiting."""
        with self._lock:
            self._on_gone = on_gone
            late = self.gone.is_set()
        if late:
            on_gone("parent process ended")

    def _run(self) -> None:
        while os.getppid() == self.parent_pid:
            self.gone.wait(POLL_S)
        with self._lock:
            self.gone.set()
            on_gone = self._on_gone
        if on_gone is not None:
            on_gone("parent process ended")
            return
        try:  # still starting: nothing of ours to close, only the dead launch's leftovers
            cleanup.remove_logdir(self.log_dir)
            cleanup.remove_orphan_shm_settled()
        finally:
            os._exit(1)


_watch: ParentWatch | None = None
_watch_lock = threading.Lock()


def start(parent_pid: int, log_dir: str | None) -> ParentWatch:
    """The process's watch on ``parent_pid``, started now if it is not running yet."""
    global _watch
    with _watch_lock:
        if _watch is None or _watch.parent_pid != parent_pid:
            _watch = ParentWatch(parent_pid, log_dir)
            _watch.start()
        return _watch
