"""Memory of a process tree as PSS (proportional set size), not RSS.

Forked workers share the fork server's pages copy-on-write; RSS counts every shared page in
every process, PSS divides it among the processes that share it, so PSS sums to what the tree
really costs. Linux only: ``/proc/PID/smaps_rollup``.
"""
from __future__ import annotations

import os
import threading


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(p) for p in fh.read().split()]
    except OSError:
        return []


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = children(todo.pop())
        out += kids
        todo += kids
    return out


def pss_bytes(pid: int) -> int:
    """PSS of one process (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def tree_pss(pid: int | None = None) -> tuple[int, int]:
    """(PSS of everything below ``pid``, number of those processes); ``pid`` itself not counted."""
    pids = descendants(os.getpid() if pid is None else pid)
    return sum(pss_bytes(p) for p in pids), len(pids)


class PeakSampler:
    """Samples ``tree_pss(pid)`` every ``interval_s`` in a thread; ``peak`` is the largest total."""

    def __init__(self, pid: int | None = None, interval_s: float = 0.5) -> None:
        self.pid, self.interval_s = pid, interval_s
        self.peak, self.procs = 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.sample()

    def sample(self) -> int:
        total, n = tree_pss(self.pid)
        if total > self.peak:
            self.peak, self.procs = total, n
        return total

    def __enter__(self) -> "PeakSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
