"""The worker process: a group of emulated UAVs sharing one Zenoh session, until told to stop.

``main(conf)`` opens the session (``with`` block, so it closes on every exit path) and hosts
each UAV of ``conf.uavs`` as its own :class:`HostedUav`: its own :class:`devices.uav.Uav`
(compute and radio threads, queues, counters, memory budget), its own transport and signer,
verifier and rejection counters, control and data subscribers and liveliness token. A UAV is
throttled, paced, counted and fails on its own: a ``stop`` for one UAV makes only that one leave
(its token goes, its ``bye`` carries its counters); a frame two UAVs of one process exchange
still crosses Zenoh and is paced by the sender's radio.

The process serves until all its UAVs have left, SIGTERM/SIGINT, its parent process ending (a
worker that ``launch`` or its fork server started; watched from the worker's first line, so one
still importing torch exits too, see :mod:`devices.parentwatch`), or the coordinator's liveliness token
staying away longer than ``grace_s`` (the coordinator died: nothing is left running). A token
that comes back within the grace (this worker was frozen, or its link dropped) gets a fresh
hello from every UAV: they rejoin.

Every sample is opened with the swarm secret (:class:`~splitinfer.core.auth.Verifier`) and checked
against its message schema; the coordinator may send control messages, peers only acks and
frames, and only from the session the roster names. Nothing a sample holds can end a loop.

Why one module of over 300 lines: the process's session, its hosted UAVs' subscribers and its
exit paths must be read together to see that every path closes the session and leaves nothing
running.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

from splitinfer.core.auth import COORD, Rejected, Rejections, Signer, Verifier
from splitinfer.core.config.kinds import resolve_kind
from splitinfer.core.wire import (WireError, check_msg, decode_msg, encode_msg, key_alive, key_coord, key_ctl,
                             key_data, run_from_key)

#: control messages each kind of sender may send a worker
FROM_COORD = ("configure", "slot", "capture", "stop", "reroute", "locate", "ping", "dilation", "go")
FROM_PEER = ("ack", "warm")


@dataclass(frozen=True)
class UavSpec:
    uav_id: int
    device: str
    memory_bytes: int | None = None  # below the kind's budget, e.g. a board with less free memory


@dataclass(frozen=True)
class WorkerConfig:
    uavs: tuple[UavSpec, ...]
    connect: tuple[str, ...]
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    swarm: str = "swarm"
    join_timeout_s: float = 60.0  # how long to wait for the coordinator
    verbose: bool = False
    shared_memory: bool = True  # False: payloads cross the TCP link even between processes of one host
    secret: bytes = field(default=b"", repr=False)
    lease_s: float = 2.0  # Zenoh link lease: a frozen peer is dropped within it
    grace_s: float = 10.0  # how long the coordinator may be away before this worker gives up
    parent_pid: int | None = None  # exit at once when this process is gone (launch's workers)
    log_dir: str | None = None  # the launch's worker log folder, removed if the parent died

    def to_json(self) -> dict:
        """Everything, the secret included: for a private pipe (the fork server's), never a command line."""
        return {"uavs": [[u.uav_id, u.device, u.memory_bytes] for u in self.uavs], "connect": list(self.connect),
                "listen": list(self.listen), "swarm": self.swarm, "join_timeout_s": self.join_timeout_s,
                "verbose": self.verbose, "shared_memory": self.shared_memory, "secret": self.secret.decode(),
                "lease_s": self.lease_s, "grace_s": self.grace_s, "parent_pid": self.parent_pid,
                "log_dir": self.log_dir}

    @classmethod
    def from_json(cls, d: dict) -> "WorkerConfig":
        return cls(tuple(UavSpec(int(i), str(dev), None if m is None else int(m)) for i, dev, m in d["uavs"]),
                   tuple(d["connect"]), tuple(d["listen"]), d["swarm"], float(d["join_timeout_s"]),
                   bool(d["verbose"]), bool(d["shared_memory"]), str(d["secret"]).encode(), float(d["lease_s"]),
                   float(d["grace_s"]), None if d["parent_pid"] is None else int(d["parent_pid"]), d.get("log_dir"))

    def argv(self) -> list[str]:
        """The ``splitinfer worker`` flags that give this configuration (the secret goes in the
        environment, see :func:`splitinfer.core.secret.child_env`; ``grace_s`` follows the lease)."""
        out: list[str] = []
        budgets = any(u.memory_bytes is not None for u in self.uavs)  # then one per UAV
        for u in self.uavs:
            out += ["--uav-id", str(u.uav_id), "--device", u.device]
            if budgets:
                m = resolve_kind(u.device).memory_bytes if u.memory_bytes is None else u.memory_bytes
                out += ["--memory-mib", repr(m / (1 << 20))]
        for e in self.connect:
            out += ["--connect", e]
        for e in self.listen:
            out += ["--listen", e]
        out += ["--swarm", self.swarm, "--join-timeout", repr(self.join_timeout_s), "--lease", repr(self.lease_s)]
        return out + (["--verbose"] if self.verbose else []) + ([] if self.shared_memory else ["--no-shared-memory"])


def _logger(uav_id: int):
    def log(msg: str) -> None:
        print(f"[uav {uav_id}] {msg}", file=sys.stderr, flush=True)
    return log


class HostedUav:
    """One UAV of the group: its Uav, transport, seals, subscribers, token and receive threads."""

    def __init__(self, session, conf: WorkerConfig, spec: UavSpec, transport_cls=None, pool=None) -> None:
        import zenoh

        from devices.transport import CTL_FIFO, ZenohTransport
        from devices.uav import Uav

        self.spec = spec
        self.uid = spec.uav_id
        self.log = _logger(spec.uav_id)
        self.kind = resolve_kind(spec.device)
        self.rejections = Rejections()
        self.signer = Signer(conf.secret, spec.uav_id)
        self.verifier = Verifier(conf.secret, self.rejections)
        self.transport = (transport_cls or ZenohTransport)(session, conf.swarm, spec.uav_id, self.signer, pool)
        self.uav = Uav(spec.uav_id, self.kind, self.transport, spec.memory_bytes, self.log)
        self.uav.rejections = self.rejections
        self.ctl_sub = session.declare_subscriber(key_ctl(conf.swarm, spec.uav_id),
                                                  zenoh.handlers.FifoChannel(CTL_FIFO))
        # activation chunks are opened, checked and reassembled in Zenoh's own receiving thread
        # (a callback): a FIFO and a thread of ours to drain it cost one more wake-up per hop
        # (0.1-0.5 ms on 2 cores); a slow callback holds Zenoh's reader, so BLOCK back-pressure
        # still reaches the sender
        self.data_sub = session.declare_subscriber(key_data(conf.swarm, spec.uav_id), self._on_data)
        self.token = session.liveliness().declare_token(key_alive(conf.swarm, spec.uav_id))
        self.leave_requested = threading.Event()
        self.why = ""
        self.left = False
        self.joined_at = time.monotonic()
        self.first_slot: float | None = None

    # --- life cycle ----------------------------------------------------------------------------

    def start(self) -> None:
        threading.Thread(target=self._ctl_loop, name=f"uav{self.uid}-ctl", daemon=True).start()
        self.uav.start()

    def joined(self, run: str) -> None:
        self.verifier.run = self.signer.run = run

    def hello(self, conf: WorkerConfig) -> None:
        self.joined_at = time.monotonic()
        self.log(f"joined swarm {conf.swarm!r}: coordinator at {', '.join(conf.connect)}, run {self.verifier.run}, "
                 f"as UAV {self.uid} ({self.kind.name}), listening on {', '.join(conf.listen)}")
        self.transport.send_up(encode_msg("hello", uav=self.uid, device=self.kind.name, pid=os.getpid(),
                                          host=os.uname().nodename, memory_bytes=self.uav.memory_bytes,
                                          mults_per_s=self.kind.mults_per_s))

    def request_leave(self, reason: str) -> None:
        if not self.leave_requested.is_set():
            self.why = reason
            self.leave_requested.set()

    def leave(self, verbose: bool, coordinator_here: bool) -> None:
        """Stop this UAV alone: its threads end, its counters go up in a ``bye``, its token goes."""
        if self.left:
            return
        self.left = True
        if verbose:
            self.log(f"stopping: {self.why or '?'}")
        self.uav.stop()
        self.uav.join(2.0)
        try:
            if self.transport.up.matching and coordinator_here:
                self.transport.send_up(encode_msg("bye", uav=self.uid, reason=self.why,
                                                  stats={**self.uav.stats(), "rejected": self.rejections.to_json()}))
        finally:
            self.token.undeclare()  # its subscribers stay until the session closes; they ignore everything

    # --- receiving -----------------------------------------------------------------------------

    def _opened(self, sample, allowed_coord, allowed_peer):
        """(sender, message, payload) of a sample we accept, else None (counted)."""
        verifier = self.verifier
        att = sample.attachment.to_bytes() if sample.attachment else b""
        payload = sample.payload.to_bytes()
        try:
            sealed = verifier.open(att, payload)
        except Rejected:
            return None
        if sealed.sender == COORD:
            if verifier.roster.setdefault(COORD, sealed.sid) != sealed.sid:
                verifier.reject("unknown-sender")
                return None
            allowed = allowed_coord
        else:
            if not verifier.known(sealed):
                return None
            allowed = allowed_peer
        return sealed, allowed, payload

    def _handle_ctl(self, sealed, allowed, payload) -> None:
        uav, transport, verifier, uid = self.uav, self.transport, self.verifier, self.uid
        msg = None
        try:
            msg = check_msg(decode_msg(sealed.body), allowed)
            if msg["type"] == "configure":
                try:
                    uav.configure(msg)
                except Exception as exc:  # e.g. a weights file missing on this host: say so now
                    transport.send_up(encode_msg("configured", uav=uid, ok=False, pid=os.getpid(),
                                                 reason=f"UAV {uid} could not load its net: {exc}"))
                    return
                roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                verifier.roster.update(roster)
                missing = transport.connect_peers(msg.get("peers", list(roster)), float(msg.get("match_timeout_s", 20)),
                                                  wait_for=list(roster))
                if missing:
                    self.log(f"no subscriber matched on {missing} within {msg.get('match_timeout_s', 20)} s")
                if msg.get("warm"):
                    transport.warm(roster)
                transport.send_up(encode_msg("configured", uav=uid, ok=not missing, unmatched=missing,
                                             pid=os.getpid()))
            elif msg["type"] == "stop":
                self.request_leave("stop message")
            else:
                if msg["type"] == "slot":
                    if self.first_slot is None:
                        self.first_slot = time.monotonic()
                        self.log(f"first slot (slot {msg.get('slot')}) {self.first_slot - self.joined_at:.1f} s after "
                                 f"joining, cell {msg.get('positions', {}).get(str(uid), '?')}, "
                                 f"layers {sorted(msg.get('hold', []))}")
                    roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                    verifier.roster = {COORD: verifier.roster.get(COORD), **roster}
                    transport.connect_peers(list(roster), 2.0)
                uav.on_ctl(msg, payload)
        except (WireError, ValueError, KeyError, TypeError) as exc:
            verifier.reject("schema")
            self.log(f"bad control message: {exc}")
            if msg and isinstance(msg.get("request"), int):  # fail its request now, not at timeout
                transport.send_up(encode_msg("failed", run=verifier.run, request=msg["request"], uav=uid,
                                             reason=f"UAV {uid} rejected a {msg.get('type')} message: {exc}"))
        except Exception as exc:  # report, keep serving
            import traceback

            self.log(traceback.format_exc())
            transport.send_up(encode_msg("error", uav=uid, reason=f"{type(exc).__name__}: {exc}"))

    def _ctl_loop(self) -> None:
        import zenoh

        while True:
            try:
                sample = self.ctl_sub.recv()
            except zenoh.ZError:
                return  # session closed
            if self.left:
                continue
            try:
                got = self._opened(sample, FROM_COORD, FROM_PEER)
                if got is not None:
                    self._handle_ctl(*got)
            except Exception as exc:  # nothing from the wire ends this loop
                self.log(f"control sample dropped: {type(exc).__name__}: {exc}")

    def _on_data(self, sample) -> None:
        """One activation chunk, in Zenoh's receiving thread; nothing in it may raise."""
        if self.left:
            return
        try:
            got = self._opened(sample, (), ())
            if got is not None:
                sealed, _allowed, payload = got
                if sealed.sender == COORD:
                    self.verifier.reject("unexpected")
                    return
                self.uav.on_chunk(sealed.body, payload, sealed.sender)
        except Exception as exc:
            self.verifier.reject("malformed")
            self.log(f"data sample dropped: {type(exc).__name__}: {exc}")


def main(conf: WorkerConfig, transport_cls=None) -> int:
    """Serve until told to stop; ``transport_cls`` (default :class:`devices.transport.ZenohTransport`)
    is what each UAV sends through."""
    from devices.memory import one_malloc_arena

    one_malloc_arena()  # before any thread of ours or Zenoh's allocates
    if conf.parent_pid is not None:  # before torch's import: a worker still starting is no orphan either
        from devices import parentwatch

        parentwatch.start(conf.parent_pid, conf.log_dir)
    try:
        return _main(conf, transport_cls)
    finally:
        if conf.parent_pid is not None and os.getppid() != conf.parent_pid:
            from devices.cleanup import own_segments, remove_logdir, remove_orphan_shm_settled, remove_segments

            remove_logdir(conf.log_dir)  # nobody else is left to clean up after the launch
            remove_segments(own_segments(), only_unmapped=False)  # the whole swarm is going down
            remove_orphan_shm_settled()  # the launch's own, which a closed session maps no more


def _main(conf: WorkerConfig, transport_cls=None) -> int:
    import torch
    import zenoh

    from devices.shm import ShmPool
    from devices.zconf import open_session

    torch.set_num_threads(1)
    zenoh.init_log_from_env_or("error")  # Zenoh's own warnings only with RUST_LOG=warn; ours are one line each
    stop = threading.Event()
    why: list[str] = []

    def request_stop(reason: str) -> None:
        if not stop.is_set():
            why.append(reason)
            stop.set()

    signal.signal(signal.SIGTERM, lambda *_: request_stop("SIGTERM"))
    signal.signal(signal.SIGINT, lambda *_: request_stop("SIGINT"))
    if conf.parent_pid is not None:  # from now on a gone parent stops this worker cleanly
        from devices import parentwatch

        parentwatch.start(conf.parent_pid, conf.log_dir).serving(request_stop)
    joined = threading.Event()  # the coordinator's token (and so the run id) is known
    run: list[str | None] = [None]
    away: list[float | None] = [None]
    rejoin = threading.Event()
    tag = f"[uav {conf.uavs[0].uav_id}]" if len(conf.uavs) == 1 else f"[uavs {','.join(str(u.uav_id) for u in conf.uavs)}]"

    with open_session(conf.listen, conf.connect, conf.secret, conf.lease_s, conf.shared_memory) as session:
        coord_sub = session.liveliness().declare_subscriber(key_coord(conf.swarm), zenoh.handlers.FifoChannel(8),
                                                            history=True)
        pool = ShmPool(conf.shared_memory)  # one per process: its UAVs' large payloads
        group = [HostedUav(session, conf, spec, transport_cls, pool) for spec in conf.uavs]

        def coord_loop() -> None:
            """The coordinator's token names the run; a gone token starts the grace period."""
            while True:
                try:
                    sample = coord_sub.recv()
                except zenoh.ZError:
                    return
                try:
                    seen = run_from_key(str(sample.key_expr))
                except WireError:
                    continue
                if run[0] is not None and seen != run[0]:
                    continue  # another run's coordinator: not ours
                if sample.kind == zenoh.SampleKind.PUT:
                    away[0] = None
                    if run[0] is None:
                        run[0] = seen
                        for h in group:
                            h.joined(seen)
                        joined.set()
                    elif rejoin.is_set():
                        rejoin.clear()
                        print(f"{tag} coordinator back: saying hello again", file=sys.stderr, flush=True)
                        for h in group:
                            if not h.left:
                                h.hello(conf)
                else:
                    away[0] = time.monotonic()
                    rejoin.set()

        threading.Thread(target=coord_loop, name="coord-watch", daemon=True).start()
        for h in group:
            h.start()
        try:
            if not _wait(lambda: joined.is_set() and all(h.transport.up.matching for h in group),
                         conf.join_timeout_s, stop):
                if not stop.is_set():
                    print(f"{tag} no coordinator answered at {', '.join(conf.connect)} within "
                          f"{conf.join_timeout_s:.0f} s", file=sys.stderr, flush=True)
                    return 3
                return 0
            for h in group:
                h.hello(conf)
            while not stop.wait(0.1):
                if away[0] is not None and time.monotonic() - away[0] > conf.grace_s:
                    request_stop("coordinator left the swarm")
                for h in group:
                    if h.leave_requested.is_set():
                        h.leave(conf.verbose, away[0] is None)
                if all(h.left for h in group):
                    break
            for h in group:
                h.request_leave(why[0] if why else "")
                h.leave(conf.verbose, away[0] is None)
            time.sleep(0.05)  # let the last messages leave before the session closes
        finally:
            for h in group:
                h.uav.stop()
                if not h.left:
                    h.token.undeclare()
    return 0


def _wait(cond, timeout_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if cond():
            return True
        time.sleep(0.02)
    return cond()
