"""The coordinator's side of the swarm: its Zenoh session (the hub), the worker processes it
started, and the stream of events coming back from the workers.

Workers are separate OS processes, each hosting a group of UAVs, forked from a fork server
that imported torch once or started as ``python -m splitinfer worker ...`` (see
:mod:`devices.launcher`; never forked from a process with a Zenoh session open). The session listens on the hub endpoint (password-authenticated with
the swarm secret, or mutual TLS under ``--tls``), declares the coordinator's liveliness token ``P/coord/<run>`` (workers learn
the run from it and exit when it stays away), one control publisher per UAV (BLOCK, matched
before use) and one subscriber for everything the workers report. What it sends is sealed
for its one receiver; each worker holds its own UAVs' credentials, never the master secret
(:class:`~splitinfer.runtime.enrolment.Enrolment`), and gets its pair keys once its hello is
admitted; what it receives is opened, schema-checked and dropped (counted) unless it comes from the UAV
it names, in the session the roster admitted (:attr:`Swarm.verifier`). The hub session, the
processes it started and the event stream share one close path, which ends all three in order.
"""
from __future__ import annotations

import queue
import signal
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from splitinfer.core.auth import Rejected, Signer, Verifier
from splitinfer.core.errors import UserError
from splitinfer.core.keyring import COORD
from splitinfer.core.keys import key_alive, key_coord, key_ctl, key_up, uav_from_key
from splitinfer.core.messages import check_msg, decode_msg
from splitinfer.core.wire import WireError
from splitinfer.runtime.enrolment import Enrolment

#: what workers may report to the coordinator
FROM_WORKER = ("hello", "configured", "slot_ready", "located", "result", "failed", "bye", "error", "pong",
               "ready")

if TYPE_CHECKING:
    from devices.spawn import WorkerProcess


@dataclass
class Event:
    kind: str  # "up" (a worker's message), "alive", "gone" (liveliness), "launcher" (start-up progress)
    uav: int
    msg: dict
    payload: bytes = b""
    sid: str = ""  # the sender's session (a hello's is admitted to the roster by the coordinator)


class Swarm:
    """Session, worker processes and events; use as a context manager so everything is stopped."""

    def __init__(self, swarm: str, listen: str, n_uavs: int, secret: bytes, run: str,
                 lease_s: float = 2.0, shared_memory: bool = True, start_method: str | None = None,
                 mode: str = "peer", tls: bool = False) -> None:
        self.swarm = swarm
        # "peer": the hub of a mesh, listening on ``listen``; "router": the centre of a star,
        # listening there; "client": a member of a star whose router (splitinfer hub) is at ``listen``
        self.mode = mode
        self.shared_memory = shared_memory
        self.listen = listen
        self.n_uavs = n_uavs
        self.enrolment = Enrolment(secret, swarm, n_uavs, tls)  # the master stays here
        self.run = run
        self.lease_s = lease_s
        self.signer = Signer(self.enrolment.keys, COORD, run)
        self.verifier = Verifier(self.enrolment.keys, run=run)
        self.rejections = self.verifier.rejections
        self.events: queue.Queue[Event] = queue.Queue()
        self.start_method = start_method  # None: workers are started elsewhere
        self.launcher = None
        self.procs: dict[int, "WorkerProcess"] = {}  # group -> its worker process
        self.group_of: dict[int, int] = {}  # uav -> group
        self._logs: dict[int, Path] = {}  # group -> its log
        self._logdir = tempfile.TemporaryDirectory(prefix="splitinfer-workers-")
        self.session = None
        self._pubs: dict[int, object] = {}
        self._pub_lock = threading.Lock()
        self._pool = None  # large payloads (the captured images) go out of a shared-memory pool of ours
        self._threads: list[threading.Thread] = []

    # --- session -------------------------------------------------------------------------------

    def open(self) -> "Swarm":
        import zenoh

        from devices.launcher import make_launcher
        from devices.zconf import error_line, open_session

        if self.start_method is not None:  # first: a fork server imports while the session opens
            from devices.launcher import take_early_fork_server

            early = take_early_fork_server() if self.start_method == "fork" else None
            if early is not None:  # started by the CLI before its own imports: adopt it and its folder
                self._logdir.cleanup()
                self._logdir, self.launcher = early
                self.launcher.listen(self._launcher_event)
            else:
                self.launcher = make_launcher(self.start_method, Path(self._logdir.name), self._launcher_event)
        zenoh.init_log_from_env_or("error")  # Zenoh's own warnings only with RUST_LOG=warn
        client = self.mode == "client"
        try:
            self.session = open_session([] if client else [self.listen], [self.listen] if client else [],
                                        **self.enrolment.login(self.mode), lease_s=self.lease_s,
                                        shared_memory=self.shared_memory, autoconnect=False, mode=self.mode)
        except zenoh.ZError as exc:
            where = "cannot reach the hub at" if client else "cannot listen on"
            raise UserError(f"{where} {self.listen}: {error_line(exc)}") from None
        s = self.session
        from devices.shm import ShmPool

        self._pool = ShmPool(self.shared_memory)
        self._token = s.liveliness().declare_token(key_coord(self.swarm, self.run))
        self._up = s.declare_subscriber(key_up(self.swarm), zenoh.handlers.FifoChannel(1024))
        self._alive = s.liveliness().declare_subscriber(key_alive(self.swarm), zenoh.handlers.FifoChannel(256),
                                                        history=True)
        for uav in range(self.n_uavs):
            self._pubs[uav] = s.declare_publisher(key_ctl(self.swarm, uav),
                                                  congestion_control=zenoh.CongestionControl.BLOCK,
                                                  reliability=zenoh.Reliability.RELIABLE, express=True)
        for target in (self._up_loop, self._alive_loop):
            t = threading.Thread(target=target, daemon=True, name=f"coord-{target.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def _drain(self, subscriber, to_event) -> None:
        """Turn every sample of ``subscriber`` into an event until the session closes; samples
        that are not ours (``to_event`` raises WireError) are dropped, never trusted."""
        import zenoh

        while True:
            try:
                sample = subscriber.recv()
            except zenoh.ZError:
                return
            try:
                self.events.put(to_event(sample))
            except (WireError, Rejected):
                continue
            except Exception:  # nothing from the wire ends this loop
                self.verifier.reject("malformed")

    def _up_loop(self) -> None:
        def to_event(sample) -> Event:
            payload = sample.payload.to_bytes()
            sealed = self.verifier.open(sample.attachment.to_bytes() if sample.attachment else b"", payload)
            try:
                msg = check_msg(decode_msg(sealed.body), FROM_WORKER)
            except WireError:
                self.verifier.reject("schema")
                raise
            if msg["uav"] != sealed.sender or not 0 <= sealed.sender < self.n_uavs:
                self.verifier.reject("unknown-sender")
                raise WireError(f"sender {sealed.sender} is not UAV {msg['uav']} of the roster")
            if msg["type"] != "hello" and not self.verifier.known(sealed):
                raise WireError(f"UAV {sealed.sender}: not the session the roster admitted")
            return Event("up", sealed.sender, msg, payload, sealed.sid)

        self._drain(self._up, to_event)

    def _alive_loop(self) -> None:
        import zenoh

        def to_event(sample) -> Event:
            kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
            uav = uav_from_key(str(sample.key_expr))
            if uav >= self.n_uavs:
                raise WireError(f"UAV {uav} is not in the roster")
            return Event(kind, uav, {})

        self._drain(self._alive, to_event)

    def next_event(self, timeout: float) -> Event | None:
        """The next event, waiting up to ``timeout`` seconds for one; None if none came."""
        try:
            return self.events.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return None

    def reserve(self, largest: int) -> None:
        """Payloads of up to ``largest`` bytes will be sent: size the shared-memory pool for them now."""
        if self._pool is not None:
            self._pool.reserve(largest)

    def send(self, uav: int, message: bytes, payload: bytes = b"") -> None:
        with self._pub_lock:
            seal = self.signer.seal(message, payload, uav)
            self._pubs[uav].put(self._pool.payload(payload), attachment=seal)

    # --- the roster of admitted sessions (its one writer is the coordinator's membership) ---------

    def sessions(self) -> dict[int, str]:
        """UAV -> the session id the roster admitted for it."""
        return dict(self.verifier.roster)

    def admit_session(self, uav: int, sid: str) -> None:
        """UAV ``uav``'s session joins the roster and gets its pair keys (before its configure)."""
        self.verifier.roster[uav] = sid
        self.send(uav, self.enrolment.keys_message(uav))

    def drop_session(self, uav: int) -> None:
        self.verifier.roster.pop(uav, None)

    def reject(self, reason: str) -> None:
        """Count a sample rejected by the coordinator itself."""
        self.verifier.reject(reason)

    def matched(self, uav: int) -> bool:
        return bool(self._pubs[uav].matching_status.matching)

    # --- processes -----------------------------------------------------------------------------

    def _launcher_event(self, text: str) -> None:
        self.events.put(Event("launcher", -1, {"text": text}))

    def start_groups(self, groups: Sequence[Sequence[tuple[int, str]]], hub: str,
                     extra: dict[int, Sequence[str]] | None = None,
                     prefix: dict[int, Sequence[str]] | None = None) -> None:
        """Start every worker process: each group of ``(uav, device)`` pairs shares one process,
        started by the launcher of ``start_method`` (see :mod:`devices.launcher`). A UAV with
        ``extra`` command-line flags or a ``prefix`` command (``ip netns exec NS``) gets a process
        of its own, spawned as a fresh interpreter under that command."""
        extra, prefix = extra or {}, prefix or {}
        if self.enrolment.tls:  # a certificate names one member: one UAV to a process
            groups = [[m] for members in groups for m in members]
        if self.launcher is None:
            raise RuntimeError("this swarm starts no workers (no start method)")
        for members in groups:
            alone = [(u, d) for u, d in members if extra.get(u) or prefix.get(u)]
            for u, d in alone:
                self._start([(u, d)], hub, extra.get(u, ()), prefix.get(u, ()))
            shared = [m for m in members if m not in alone]
            if shared:
                self._start(shared, hub, (), ())

    def spawn(self, uav: int, device: str, hub: str, extra: Sequence[str] = (), prefix: Sequence[str] = ()) -> None:
        """Start one UAV in a process of its own; with a ``prefix`` (``ip netns exec NS``) it is a
        fresh interpreter started by that command (a forked process stays in this namespace)."""
        self.start_groups([[(uav, device)]], hub, {uav: extra}, {uav: prefix})

    def _start(self, members: Sequence[tuple[int, str]], hub: str, extra: Sequence[str],
               prefix: Sequence[str]) -> None:
        from devices.workerconf import UavSpec, WorkerConfig

        star = {} if self.mode == "peer" else {"listen": (), "mode": "client"}  # a star's member listens nowhere
        if self.enrolment.tls and self.mode == "peer":
            star = {"listen": (self.enrolment.endpoint("tcp/127.0.0.1:0"),)}
        conf = WorkerConfig(tuple(UavSpec(u, d) for u, d in members), (hub,), swarm=self.swarm, **star,
                            shared_memory=self.shared_memory, lease_s=self.lease_s,
                            credential=self.enrolment.credential([u for u, _ in members]),
                            grace_s=max(5.0, 3 * self.lease_s))
        group = len(self.procs)
        log = Path(self._logdir.name) / f"group{group}-uav{members[0][0]}.log"
        self._logs[group] = log
        for u, _ in members:
            self.group_of[u] = group
        self.procs[group] = self.launcher.start(conf, log, prefix=prefix, extra=extra)

    def launcher_status(self) -> str:
        return self.launcher.status() if self.launcher is not None else ""

    def pid(self, uav: int) -> int | None:
        """The process id of the UAV's worker while it runs, else None (shared by its group-mates)."""
        p = self.procs.get(self.group_of.get(uav, -1))
        return p.pid if p is not None and p.poll() is None else None

    def private_file(self, name: str, text: str) -> Path:
        """A file in this swarm's own folder (removed with it), e.g. a device kind for a worker."""
        path = Path(self._logdir.name) / name
        path.write_text(text)
        return path

    def exited(self) -> dict[int, int]:
        """Exit status of every UAV whose worker process has ended."""
        done = {g: p.poll() for g, p in self.procs.items()}
        return {u: done[g] for u, g in self.group_of.items() if done[g] is not None}

    def log_tail(self, uav: int, lines: int = 5) -> str:
        path = self._logs.get(self.group_of.get(uav, -1))
        if path is None or not path.exists():
            return ""
        text = path.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:])

    def stop_processes(self, grace_s: float = 4.0) -> None:
        """Every worker this swarm started ends: asked by message, then SIGTERM, then SIGKILL."""
        deadline = time.monotonic() + grace_s
        for stage in ("wait", "term", "kill"):
            for p in self.procs.values():
                if p.poll() is None and stage == "term":
                    p.signal(signal.SIGTERM)
                elif p.poll() is None and stage == "kill":
                    p.signal(signal.SIGKILL)
            for p in self.procs.values():
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            if all(p.poll() is not None for p in self.procs.values()):
                return
            deadline = time.monotonic() + (2.0 if stage == "wait" else 5.0)

    # --- context -------------------------------------------------------------------------------

    def __enter__(self) -> "Swarm":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            if self.session is not None and any(p.poll() is None for p in self.procs.values()):
                from splitinfer.core.messages import encode_msg

                for uav in self._pubs:  # best effort: ask first, then signals
                    try:
                        self.send(uav, encode_msg("stop", run=self.run))
                    except Exception:
                        pass
            self.stop_processes(grace_s=3.0 if self.procs else 0)
            if self.launcher is not None:
                self.launcher.close()
        finally:
            if self.session is not None:
                from devices.cleanup import own_segments, remove_own_segments_at_exit, remove_segments

                segments = own_segments()
                try:
                    self._token.undeclare()
                except Exception:
                    pass
                self.session.close()
                self.session = None
                self._pool = None  # its segment goes with it
                # Zenoh leaves them behind at exit. This process's own segment stays mapped until it
                # exits and a later session in this process reuses it (a test run opens many), so it
                # is removed only at exit: unlinked now, the next session's peers could not open it.
                remove_segments(segments, only_unmapped=True)
                remove_own_segments_at_exit()
            for t in self._threads:
                t.join(1.0)
            self._logdir.cleanup()
