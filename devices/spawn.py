"""Worker processes started as fresh interpreters, and what a started worker process is to its starter.

:class:`SpawnLauncher` runs each group as ``[*prefix] python -m splitinfer worker ...`` behind an
optional prefix command (``ip netns exec NAME``, ``taskset -c 1``, ...): the group's
configuration as flags (:meth:`devices.workerconf.WorkerConfig.argv`), its UAVs' credential, the
parent's pid and the log folder in its environment (:mod:`devices.worker_env`), never on its
command line. Every launcher hands back a :class:`WorkerProcess` (``pid``, ``poll``, ``signal``,
``wait``; ``kill`` and ``terminate`` from :class:`Signals`).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, Sequence

from devices.worker_env import LOGDIR_ENV, PARENT_ENV, worker_env

if TYPE_CHECKING:
    from devices.workerconf import WorkerConfig


class WorkerProcess(Protocol):
    pid: int | None

    def poll(self) -> int | None: ...
    def signal(self, sig: int) -> None: ...
    def wait(self, timeout: float | None = None) -> int | None: ...


class Signals:
    """``kill`` and ``terminate`` as on ``subprocess.Popen``, for a process with ``signal(sig)``."""

    def kill(self) -> None:
        self.signal(signal.SIGKILL)

    def terminate(self) -> None:
        self.signal(signal.SIGTERM)


class Spawned(Signals):
    def __init__(self, popen: subprocess.Popen) -> None:
        self.popen = popen
        self.pid = popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def wait(self, timeout: float | None = None) -> int | None:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None


class SpawnLauncher:
    """Each group as ``[*prefix] python -m splitinfer worker ...``: a fresh interpreter, no fork."""

    def __init__(self, prefix: Sequence[str] = ()) -> None:
        self.prefix = tuple(prefix)

    def start(self, conf: WorkerConfig, log: Path, prefix: Sequence[str] | None = None,
              extra: Sequence[str] = ()) -> WorkerProcess:
        from splitinfer.core.credential import child_env

        cmd = [*(self.prefix if prefix is None else prefix), sys.executable, "-m", "splitinfer", "worker",
               *conf.argv(), *extra]
        # the credential in the environment, never on the command line; the worker exits when we do
        env = {**worker_env(), **child_env(conf.credential), PARENT_ENV: str(os.getpid()), LOGDIR_ENV: str(log.parent)}
        with open(log, "ab") as fh:
            return Spawned(subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                                            env=env))

    def status(self) -> str:
        return "spawning worker interpreters"

    def close(self) -> None:
        pass
