"""The worker process: one emulated UAV in one Zenoh session, until told to stop.

``main(conf)`` opens the session (``with`` block, so it closes on every exit path), announces
the UAV with a liveliness token, says hello to the coordinator, then serves control messages
and activation frames until a ``stop`` message, SIGTERM/SIGINT, its parent process ending (a
worker that ``launch`` started), or the coordinator's liveliness token staying away longer than
``grace_s`` (the coordinator died: nothing is left running). A token that comes back within the
grace (this worker was frozen, or its link dropped) gets a fresh hello: the UAV rejoins.

Every sample is opened with the swarm secret (:class:`~splitinfer.auth.Verifier`) and checked
against its message schema; the coordinator may send control messages, peers only acks and
frames, and only from the session the roster names. Nothing a sample holds can end a loop.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

from splitinfer.auth import COORD, Rejected, Rejections, Signer, Verifier
from splitinfer.config.kinds import resolve_kind
from splitinfer.wire import (WireError, check_msg, decode_msg, encode_msg, key_alive, key_coord, key_ctl,
                             key_data, run_from_key)

#: control messages each kind of sender may send a worker
FROM_COORD = ("configure", "slot", "capture", "stop", "reroute", "locate", "ping", "dilation", "go")
FROM_PEER = ("ack",)


@dataclass(frozen=True)
class WorkerConfig:
    uav_id: int
    device: str
    connect: tuple[str, ...]
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    swarm: str = "swarm"
    memory_bytes: int | None = None  # below the kind's budget, e.g. a board with less free memory
    join_timeout_s: float = 60.0  # how long to wait for the coordinator
    verbose: bool = False
    shared_memory: bool = True  # False: payloads cross the TCP link even between processes of one host
    secret: bytes = field(default=b"", repr=False)
    lease_s: float = 2.0  # Zenoh link lease: a frozen peer is dropped within it
    grace_s: float = 10.0  # how long the coordinator may be away before this worker gives up
    parent_pid: int | None = None  # exit at once when this process is gone (launch's workers)
    log_dir: str | None = None  # the launch's worker log folder, removed if the parent died


def _log(conf: WorkerConfig):
    def log(msg: str) -> None:
        print(f"[uav {conf.uav_id}] {msg}", file=sys.stderr, flush=True)
    return log


def _main(conf: WorkerConfig, transport_cls=None) -> int:
    import torch
    import zenoh

    from devices.transport import CTL_FIFO, DATA_FIFO, ZenohTransport
    from devices.uav import Uav
    from devices.zconf import open_session

    torch.set_num_threads(1)
    zenoh.init_log_from_env_or("error")  # Zenoh's own warnings only with RUST_LOG=warn; ours are one line each
    log = _log(conf)
    kind = resolve_kind(conf.device)
    stop = threading.Event()
    why: list[str] = []

    def request_stop(reason: str) -> None:
        if not stop.is_set():
            why.append(reason)
            stop.set()

    signal.signal(signal.SIGTERM, lambda *_: request_stop("SIGTERM"))
    signal.signal(signal.SIGINT, lambda *_: request_stop("SIGINT"))
    if conf.parent_pid is not None:  # from the start: a launch killed while spawning leaves no orphan
        def watch_parent() -> None:
            while not stop.wait(0.2):
                if os.getppid() != conf.parent_pid:
                    request_stop("parent process ended")

        threading.Thread(target=watch_parent, name=f"uav{conf.uav_id}-parent", daemon=True).start()
    rejections = Rejections()
    signer = Signer(conf.secret, conf.uav_id)
    verifier = Verifier(conf.secret, rejections)
    joined = threading.Event()  # the coordinator's token (and so the run id) is known
    joined_at: list[float] = [time.monotonic()]
    first_slot: list[float] = []

    with open_session(conf.listen, conf.connect, conf.secret, conf.lease_s, conf.shared_memory) as session:
        transport = (transport_cls or ZenohTransport)(session, conf.swarm, conf.uav_id, signer)
        uav = Uav(conf.uav_id, kind, transport, conf.memory_bytes, log)
        uav.rejections = rejections
        ctl_sub = session.declare_subscriber(key_ctl(conf.swarm, conf.uav_id), zenoh.handlers.FifoChannel(CTL_FIFO))
        data_sub = session.declare_subscriber(key_data(conf.swarm, conf.uav_id),
                                              zenoh.handlers.FifoChannel(DATA_FIFO))
        coord_sub = session.liveliness().declare_subscriber(key_coord(conf.swarm), zenoh.handlers.FifoChannel(8),
                                                            history=True)
        token = session.liveliness().declare_token(key_alive(conf.swarm, conf.uav_id))

        def hello() -> None:
            transport.send_up(encode_msg("hello", uav=conf.uav_id, device=kind.name, pid=os.getpid(),
                                         host=os.uname().nodename, memory_bytes=uav.memory_bytes,
                                         mults_per_s=kind.mults_per_s))

        def opened(sample, allowed_coord, allowed_peer):
            """(sender, message, payload) of a sample we accept, else None (counted)."""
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

        def handle_ctl(sealed, allowed, payload) -> None:
            msg = None
            try:
                msg = check_msg(decode_msg(sealed.body), allowed)
                if msg["type"] == "configure":
                    try:
                        uav.configure(msg)
                    except Exception as exc:  # e.g. a weights file missing on this host: say so now
                        transport.send_up(encode_msg("configured", uav=conf.uav_id, ok=False, pid=os.getpid(),
                                                     reason=f"UAV {conf.uav_id} could not load its net: {exc}"))
                        return
                    roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                    verifier.roster.update(roster)
                    missing = transport.connect_peers(msg.get("peers", list(roster)), float(msg.get("match_timeout_s", 20)),
                                                      wait_for=list(roster))
                    if missing:
                        log(f"no subscriber matched on {missing} within {msg.get('match_timeout_s', 20)} s")
                    transport.send_up(encode_msg("configured", uav=conf.uav_id, ok=not missing,
                                                 unmatched=missing, pid=os.getpid()))
                elif msg["type"] == "stop":
                    request_stop("stop message")
                else:
                    if msg["type"] == "slot":
                        if not first_slot:
                            first_slot.append(time.monotonic())
                            log(f"first slot (slot {msg.get('slot')}) {first_slot[0] - joined_at[0]:.1f} s after "
                                f"joining, cell {msg.get('positions', {}).get(str(conf.uav_id), '?')}, "
                                f"layers {sorted(msg.get('hold', []))}")
                        roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                        verifier.roster = {COORD: verifier.roster.get(COORD), **roster}
                        transport.connect_peers(list(roster), 2.0)
                    uav.on_ctl(msg, payload)
            except (WireError, ValueError, KeyError, TypeError) as exc:
                verifier.reject("schema")
                log(f"bad control message: {exc}")
                if msg and isinstance(msg.get("request"), int):  # fail its request now, not at timeout
                    transport.send_up(encode_msg("failed", run=verifier.run, request=msg["request"],
                                                 uav=conf.uav_id, reason=f"UAV {conf.uav_id} rejected a "
                                                 f"{msg.get('type')} message: {exc}"))
            except Exception as exc:  # report, keep serving
                import traceback

                log(traceback.format_exc())
                transport.send_up(encode_msg("error", uav=conf.uav_id, reason=f"{type(exc).__name__}: {exc}"))

        def ctl_loop() -> None:
            while True:
                try:
                    sample = ctl_sub.recv()
                except zenoh.ZError:
                    return  # session closed
                try:
                    got = opened(sample, FROM_COORD, FROM_PEER)
                    if got is not None:
                        handle_ctl(*got)
                except Exception as exc:  # nothing from the wire ends this loop
                    log(f"control sample dropped: {type(exc).__name__}: {exc}")

        def data_loop() -> None:
            while True:
                try:
                    sample = data_sub.recv()
                except zenoh.ZError:
                    return
                try:
                    got = opened(sample, (), ())
                    if got is not None:
                        sealed, _allowed, payload = got
                        if sealed.sender == COORD:
                            verifier.reject("unexpected")
                            continue
                        uav.on_chunk(sealed.body, payload, sealed.sender)
                except Exception as exc:
                    verifier.reject("malformed")
                    log(f"data sample dropped: {type(exc).__name__}: {exc}")

        def coord_loop() -> None:
            """The coordinator's token names the run; a gone token starts the grace period."""
            while True:
                try:
                    sample = coord_sub.recv()
                except zenoh.ZError:
                    return
                try:
                    run = run_from_key(str(sample.key_expr))
                except WireError:
                    continue
                if verifier.run is not None and run != verifier.run:
                    continue  # another run's coordinator: not ours
                if sample.kind == zenoh.SampleKind.PUT:
                    away[0] = None
                    if verifier.run is None:
                        verifier.run = signer.run = run
                        joined.set()
                    elif rejoin.is_set():
                        rejoin.clear()
                        log("coordinator back: saying hello again")
                        hello()
                else:
                    away[0] = time.monotonic()
                    rejoin.set()

        away: list[float | None] = [None]
        rejoin = threading.Event()
        threads = [threading.Thread(target=f, name=f"uav{conf.uav_id}-{f.__name__}", daemon=True)
                   for f in (ctl_loop, data_loop, coord_loop)]
        for t in threads:
            t.start()
        uav.start()
        try:
            if not _wait(lambda: joined.is_set() and transport.up.matching, conf.join_timeout_s, stop):
                if not stop.is_set():
                    log(f"no coordinator answered at {', '.join(conf.connect)} within {conf.join_timeout_s:.0f} s")
                    return 3
                return 0
            hello()
            joined_at[0] = time.monotonic()
            log(f"joined swarm {conf.swarm!r}: coordinator at {', '.join(conf.connect)}, run {verifier.run}, "
                f"as UAV {conf.uav_id} ({kind.name}), listening on {', '.join(conf.listen)}")
            while not stop.wait(0.1):
                if away[0] is not None and time.monotonic() - away[0] > conf.grace_s:
                    request_stop("coordinator left the swarm")
            if conf.verbose:
                log(f"stopping: {why[0] if why else '?'}")
            uav.stop()
            uav.join(2.0)
            if transport.up.matching and away[0] is None:
                transport.send_up(encode_msg("bye", uav=conf.uav_id, reason=why[0] if why else "",
                                             stats={**uav.stats(), "rejected": rejections.to_json()}))
                time.sleep(0.05)  # let the last message leave before the session closes
        finally:
            uav.stop()
            token.undeclare()
    return 0


def main(conf: WorkerConfig, transport_cls=None) -> int:
    """Serve until told to stop; ``transport_cls`` (default :class:`devices.transport.ZenohTransport`)
    is what the UAV sends through."""
    try:
        return _main(conf, transport_cls)
    finally:
        if conf.parent_pid is not None and os.getppid() != conf.parent_pid:
            from devices.cleanup import own_segments, remove_logdir, remove_orphan_shm, remove_segments

            remove_logdir(conf.log_dir)  # nobody else is left to clean up after the launch
            remove_segments(own_segments(), only_unmapped=False)  # the whole swarm is going down
            remove_orphan_shm()


def _wait(cond, timeout_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if cond():
            return True
        time.sleep(0.02)
    return cond()
