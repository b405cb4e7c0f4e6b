"""How worker processes start: forked from a fork server, or spawned as fresh interpreters.

Two launchers start groups (one worker process hosting one or more UAVs, see
:class:`devices.workerconf.WorkerConfig`; which UAVs share one: :mod:`devices.grouping`) and hand
back a :class:`devices.spawn.WorkerProcess` (``pid``, ``poll``, ``signal``, ``wait``):

- :class:`ForkLauncher` (``launch --start-method fork``): a fork server (:mod:`devices.forkserver`) imports torch
  and the runtime once and forks each group from it, so a group starts in milliseconds and
  shares those pages copy-on-write instead of paying 2.5 s and 0.65 GB for its own ``import
  torch``;
- :class:`devices.spawn.SpawnLauncher`: ``python -m splitinfer worker ...`` as a fresh interpreter, behind an
  optional prefix command (``ip netns exec NAME``, ``taskset -c 1``, ...). A forked child stays
  in the fork server's network namespace and cgroup, so a group that needs a prefix is always
  spawned: ``ForkLauncher.start(conf, log, prefix=[...])`` does that by itself.

:func:`start_fork_server_early` starts a fork server before the caller knows it will need one,
so that torch's import overlaps the caller's own preparation.
"""
from __future__ import annotations

import atexit
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from devices.spawn import Signals, SpawnLauncher, WorkerProcess
from devices.worker_env import LOGDIR_ENV, worker_env

if TYPE_CHECKING:
    from devices.workerconf import WorkerConfig


# --- fork server ---------------------------------------------------------------------------------

class _Forked(Signals):
    def __init__(self, server: "ForkLauncher", ident: int) -> None:
        self.server = server
        self.ident = ident
        self.pid: int | None = None
        self.returncode: int | None = None
        self.done = threading.Event()

    def poll(self) -> int | None:
        return self.returncode

    def signal(self, sig: int) -> None:
        if self.returncode is None:
            self.server.send({"op": "signal", "id": self.ident, "sig": int(sig)})

    def wait(self, timeout: float | None = None) -> int | None:
        self.done.wait(timeout)
        return self.returncode

    def ended(self, rc: int) -> None:
        """The fork server reports this process exited with ``rc``."""
        self.returncode = rc
        self.done.set()


class ForkLauncher:
    """Groups forked from one fork server, started at once so it imports while the caller prepares."""

    def __init__(self, log: Path, on_event: Callable[[str], None] | None = None) -> None:
        self._on_event = on_event or (lambda _text: None)
        self._told_ready = False
        self._spawn = SpawnLauncher()
        self._procs: dict[int, _Forked] = {}
        self._lock = threading.Lock()
        self._next = 0
        self.ready = threading.Event()
        self.import_s: float | None = None
        self.started = time.monotonic()
        self._log = open(log, "ab")
        self.logdir = str(Path(log).parent)
        self.server = subprocess.Popen([sys.executable, "-m", "devices.forkserver"], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE, stderr=self._log,
                                       env={**worker_env(), LOGDIR_ENV: self.logdir})
        self._reader = threading.Thread(target=self._read, name="forkserver-events", daemon=True)
        self._reader.start()

    def start(self, conf: WorkerConfig, log: Path, prefix: Sequence[str] | None = None,
              extra: Sequence[str] = ()) -> WorkerProcess:
        if prefix or extra:  # a prefix command (another namespace) or raw flags need a fresh interpreter
            return self._spawn.start(conf, log, prefix, extra)
        with self._lock:
            ident = self._next
            self._next += 1
            proc = self._procs[ident] = _Forked(self, ident)
        import dataclasses

        conf = dataclasses.replace(conf, log_dir=self.logdir)
        self.send({"op": "fork", "id": ident, "conf": conf.to_json(), "log": str(log)})
        return proc

    def status(self) -> str:
        if self.ready.is_set():
            return f"fork server imported torch and the runtime in {self.import_s:.1f} s; forking workers"
        if self.server.poll() is not None:
            return f"fork server exited with status {self.server.returncode}"
        return f"fork server importing torch and the runtime ({time.monotonic() - self.started:.1f} s)"

    def listen(self, on_event: Callable[[str], None]) -> None:
        """Send progress to ``on_event`` from now on (the server may be ready already)."""
        self._on_event = on_event
        self._tell_ready()

    def _tell_ready(self) -> None:
        with self._lock:
            tell = self.ready.is_set() and not self._told_ready
            self._told_ready = self._told_ready or tell
        if tell:
            self._on_event(self.status())

    def send(self, cmd: dict) -> None:
        """One command to the fork server (nothing, once it is gone)."""
        try:
            with self._lock:
                self.server.stdin.write((json.dumps(cmd) + "\n").encode())
                self.server.stdin.flush()
        except (BrokenPipeError, ValueError, OSError):
            pass  # the server is gone; its children's exits are reported by _read's end

    def _read(self) -> None:
        for line in self.server.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            kind = ev.get("ev")
            if kind == "ready":
                self.import_s = float(ev.get("import_s", 0.0))
                with self._lock:
                    self.ready.set()
                self._tell_ready()
                continue
            proc = self._procs.get(ev.get("id"))
            if proc is None:
                continue
            if kind == "forked":
                proc.pid = int(ev["pid"])
            elif kind == "exit":
                proc.ended(int(ev["rc"]))
        # the server is gone (it stops its children before it exits, and they die with it)
        rc = self.server.wait()
        for proc in self._procs.values():
            if proc.returncode is None:
                proc.ended(rc if rc else -1)

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the server; it stops every child it forked first (SIGTERM, then SIGKILL)."""
        self.send({"op": "close"})  # a clean end: the swarm removes its own folder
        try:
            self.server.stdin.close()
        except OSError:
            pass
        try:
            self.server.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.server.kill()
            self.server.wait()
        self._reader.join(2.0)
        self._log.close()


def make_launcher(method: str, logdir: Path, on_event: Callable[[str], None] | None = None) -> SpawnLauncher | ForkLauncher:
    """The launcher for ``method`` (``fork`` or ``spawn``); ``on_event`` hears its progress."""
    if method == "fork":
        return ForkLauncher(Path(logdir) / "forkserver.log", on_event)
    if method == "spawn":
        return SpawnLauncher()
    raise ValueError(f"unknown start method {method!r}")


# --- a fork server started early -----------------------------------------------------------------

_early: tuple[tempfile.TemporaryDirectory, ForkLauncher] | None = None


def start_fork_server_early() -> None:
    """Start a fork server now, in a fresh worker log folder, so that it imports torch while this
    process is still importing and preparing (on 2 cores the two imports run side by side
    instead of one after the other). The next :func:`take_early_fork_server` hands it over; if
    nobody takes it (bad input found later), it is stopped and its folder removed at exit."""
    global _early
    if _early is None:
        logdir = tempfile.TemporaryDirectory(prefix="splitinfer-workers-")
        _early = (logdir, ForkLauncher(Path(logdir.name) / "forkserver.log"))
        atexit.register(_discard_early)


def take_early_fork_server() -> tuple[tempfile.TemporaryDirectory, ForkLauncher] | None:
    """The fork server :func:`start_fork_server_early` started and its log folder, once; else None."""
    global _early
    early, _early = _early, None
    return early


def _discard_early() -> None:
    early = take_early_fork_server()
    if early is not None:
        logdir, launcher = early
        launcher.server.kill()  # still importing, or idle: it has no children
        launcher.close(2.0)
        logdir.cleanup()
