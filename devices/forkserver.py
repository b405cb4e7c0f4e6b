"""A fork server for UAV worker processes: import torch and the runtime once, fork each worker.

``import torch`` costs about 2.5 s and 0.65 GB per process on this machine kind;
a worker forked from a process that already imported it starts in milliseconds and shares
those pages copy-on-write. The server is started as ``python -m devices.forkserver`` by
:class:`devices.launcher.ForkLauncher` and speaks JSON lines:

- on stdin, commands: ``{"op": "fork", "id": N, "conf": {...}, "log": PATH}`` (a worker group,
  see :class:`devices.workerconf.WorkerConfig`) and ``{"op": "signal", "id": N, "sig": S}``;
- on stdout, events: ``{"ev": "ready", "import_s": ...}`` once the imports are done,
  ``{"ev": "forked", "id": N, "pid": P}`` and ``{"ev": "exit", "id": N, "rc": R}``.

What makes forking safe here: the server stays single-threaded (BLAS/OpenMP pools pinned to one
thread before any import, so torch's warm-up ops run inline; it checks before every fork), opens no Zenoh session (each child opens its
own after the fork; a session does not survive a fork), and only the server signals its
children, so a pid it has reaped is never signalled. Nothing outlives it: stdin closing (the
launcher ended, however it ended) makes it stop every child (SIGTERM, then SIGKILL) and exit,
removing the launch's log folder and orphaned Zenoh shared memory if the launcher was killed;
each child gets SIGTERM if the server itself dies (``PR_SET_PDEATHSIG``).
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys
import time

#: One thread per pool: the workers use one (``torch.set_num_threads(1)``) and the server must not have threads at fork.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: What every worker needs, imported once here (torchvision is not: workers build units from torch.nn).
PRELOAD = ("numpy", "torch", "zenoh", "devices.worker", "devices.hosted", "devices.uav", "devices.compute",
           "devices.radio", "devices.receiver", "devices.staging", "devices.custody", "devices.layers",
           "devices.queues", "devices.transport", "devices.clock", "devices.zconf", "splitinfer.core.nets",
           "splitinfer.core.wire", "splitinfer.core.keys", "splitinfer.core.messages", "splitinfer.core.channel", "splitinfer.core.config")

#: After stdin closes: how long children get between SIGTERM and SIGKILL.
STOP_GRACE_S = 5.0


def _emit(event: dict) -> None:
    try:
        os.write(1, (json.dumps(event) + "\n").encode())
    except OSError:  # BrokenPipeError: the launcher is gone; the clean-up that follows must still run
        pass


def _preload() -> float:
    import importlib

    t0 = time.perf_counter()
    for name in PRELOAD:
        importlib.import_module(name)
    import gc

    import torch

    from devices.compute import prime_torch

    torch.set_num_threads(1)  # with one thread, the ops below run inline: no pool thread is started
    prime_torch()  # torch's one-time conv/linear set-up (0.8 s per fresh process), paid once here
    gc.collect()
    gc.freeze()  # children's collections skip everything imported here, so they do not dirty these pages
    return time.perf_counter() - t0


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 1


def _die_with_parent(sig: int = signal.SIGTERM) -> None:
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(sig))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the server still stops its children when its stdin closes


def _child(conf_json: dict, log: str, server_fds: tuple[int, ...]) -> None:
    """In the forked child: detach from the server's pipes, log to ``log``, run the worker group."""
    rc = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _die_with_parent()
        if os.getppid() == 1:
            os._exit(1)  # the server died between fork and prctl
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        for f in (fd, null, *server_fds):
            try:
                os.close(f)
            except OSError:
                pass
        import dataclasses

        from devices.worker import main
        from devices.workerconf import WorkerConfig

        # its parent is this server, which lives exactly as long as the launcher (stdin)
        rc = main(dataclasses.replace(WorkerConfig.from_json(conf_json), parent_pid=os.getppid()))
    except BaseException:  # noqa: BLE001 - a child must never return into the server's loop
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc)


class Server:
    def __init__(self) -> None:
        self.children: dict[int, int] = {}  # pid -> id
        self.by_id: dict[int, int] = {}  # id -> pid
        self.buf = b""
        self.closing = False  # the launcher said it is closing us (a clean end)
        self.terminated = False  # SIGTERM (the launcher died: PR_SET_PDEATHSIG) ends the loop like stdin's end

    def fork(self, cmd: dict) -> None:
        if _threads() > 1:  # forking a threaded process can copy a held lock: refuse, loudly
            print(f"fork server has {_threads()} threads; refusing to fork", file=sys.stderr, flush=True)
            _emit({"ev": "exit", "id": cmd["id"], "rc": 70})
            return
        pid = os.fork()
        if pid == 0:
            _child(cmd["conf"], cmd["log"], (self.stdin_fd,))
        self.children[pid] = cmd["id"]
        self.by_id[cmd["id"]] = pid
        _emit({"ev": "forked", "id": cmd["id"], "pid": pid})

    def close(self, cmd: dict) -> None:
        self.closing = True

    def signal(self, cmd: dict) -> None:
        pid = self.by_id.get(cmd["id"])
        if pid is not None:
            try:
                os.kill(pid, int(cmd["sig"]))
            except ProcessLookupError:
                pass

    def reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            ident = self.children.pop(pid, None)
            if ident is not None:
                self.by_id.pop(ident, None)
                _emit({"ev": "exit", "id": ident, "rc": os.waitstatus_to_exitcode(status)})

    def stop_all(self, grace_s: float = STOP_GRACE_S) -> None:
        for pid in list(self.children):
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace_s
        while self.children and time.monotonic() < deadline:
            self.reap()
            time.sleep(0.02)
        for pid in list(self.children):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        while self.children:
            try:
                pid, _ = os.waitpid(-1, 0)
            except ChildProcessError:
                break
            self.children.pop(pid, None)

    def serve(self) -> int:
        self.stdin_fd = sys.stdin.fileno()
        try:
            while not self.terminated:
                ready, _, _ = select.select([self.stdin_fd], [], [], 0.05)
                self.reap()
                if not ready:
                    continue
                data = os.read(self.stdin_fd, 65536)
                if not data:
                    return 0  # the launcher is gone: stop everything
                self.buf += data
                while b"\n" in self.buf:
                    line, self.buf = self.buf.split(b"\n", 1)
                    if line.strip():
                        cmd = json.loads(line)
                        getattr(self, cmd["op"])(cmd)
        finally:
            killed = not self.closing  # stdin ended without "close": the launcher was killed, nobody else cleans up
            if killed:
                from devices.cleanup import remove_logdir
                from devices.worker_env import LOGDIR_ENV

                remove_logdir(os.environ.get(LOGDIR_ENV))  # children keep their open log files
                from devices.cleanup import own_segments

                segments = set().union(*(own_segments(pid) for pid in self.children))  # theirs and the launcher's
            self.stop_all(0.5 if killed else STOP_GRACE_S)  # killed: nobody is left to say goodbye to
            if killed:
                from devices.cleanup import remove_orphan_shm_settled, remove_segments

                remove_segments(segments, only_unmapped=False)  # the whole swarm is down
                remove_orphan_shm_settled()


def main() -> int:
    if any(os.environ.get(k) != v for k, v in THREAD_ENV.items()):
        # the BLAS pool starts at import: it must see these before anything is imported
        os.execve(sys.executable, [sys.executable, "-m", "devices.forkserver"], {**os.environ, **THREAD_ENV})
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the launcher, which closes our stdin
    server = Server()

    def on_term(*_) -> None:
        # a flag, not an exception: raised inside serve()'s clean-up (stdin's end and the launcher's
        # death come together), an exception would cut it short and leave segments behind
        server.terminated = True

    signal.signal(signal.SIGTERM, on_term)
    _die_with_parent()
    import_s = _preload()
    _emit({"ev": "ready", "import_s": round(import_s, 3), "pid": os.getpid()})
    return server.serve()


if __name__ == "__main__":
    sys.exit(main())
