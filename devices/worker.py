"""The worker process: one emulated UAV in one Zenoh session, until told to stop.

``main(conf)`` opens the session (``with`` block, so it closes on every exit path), announces
the UAV with a liveliness token, says hello to the coordinator, then serves control messages
and activation frames until a ``stop`` message, SIGTERM/SIGINT, or the coordinator's
liveliness token disappearing (the coordinator died: nothing is left running).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

from splitinfer.config import DEVICE_KINDS
from splitinfer.wire import (WireError, decode_msg, encode_msg, key_alive, key_coord, key_ctl,
                             key_data)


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
    extra: dict = field(default_factory=dict)


def _log(conf: WorkerConfig):
    def log(msg: str) -> None:
        print(f"[uav {conf.uav_id}] {msg}", file=sys.stderr, flush=True)
    return log


def main(conf: WorkerConfig) -> int:
    import torch
    import zenoh

    from devices.transport import CTL_FIFO, DATA_FIFO, ZenohTransport
    from devices.uav import Uav
    from devices.zconf import peer_config

    torch.set_num_threads(1)
    zenoh.init_log_from_env_or("warn")
    log = _log(conf)
    kind = DEVICE_KINDS[conf.device]
    stop = threading.Event()
    why: list[str] = []

    def request_stop(reason: str) -> None:
        if not stop.is_set():
            why.append(reason)
            stop.set()

    signal.signal(signal.SIGTERM, lambda *_: request_stop("SIGTERM"))
    signal.signal(signal.SIGINT, lambda *_: request_stop("SIGINT"))

    with zenoh.open(peer_config(conf.listen, conf.connect, conf.shared_memory)) as session:
        transport = ZenohTransport(session, conf.swarm, conf.uav_id)
        uav = Uav(conf.uav_id, kind, transport, conf.memory_bytes, log)
        ctl_sub = session.declare_subscriber(key_ctl(conf.swarm, conf.uav_id), zenoh.handlers.FifoChannel(CTL_FIFO))
        data_sub = session.declare_subscriber(key_data(conf.swarm, conf.uav_id),
                                              zenoh.handlers.FifoChannel(DATA_FIFO))
        coord_sub = session.liveliness().declare_subscriber(key_coord(conf.swarm), zenoh.handlers.FifoChannel(8),
                                                            history=True)
        token = session.liveliness().declare_token(key_alive(conf.swarm, conf.uav_id))

        def ctl_loop() -> None:
            while True:
                try:
                    sample = ctl_sub.recv()
                except zenoh.ZError:
                    return  # session closed
                msg = None
                try:
                    msg = decode_msg(sample.attachment.to_bytes() if sample.attachment else b"")
                    payload = sample.payload.to_bytes()
                    if msg["type"] == "configure":
                        try:
                            uav.configure(msg)
                        except Exception as exc:  # e.g. a weights file missing on this host: say so now
                            transport.send_up(encode_msg("configured", uav=conf.uav_id, ok=False, pid=os.getpid(),
                                                         reason=f"UAV {conf.uav_id} could not load its net: {exc}"))
                            continue
                        missing = transport.connect_peers(msg["roster"], float(msg.get("match_timeout_s", 20)))
                        transport.send_up(encode_msg("configured", uav=conf.uav_id, ok=not missing,
                                                     unmatched=missing, pid=os.getpid()))
                    elif msg["type"] == "stop":
                        request_stop("stop message")
                    else:
                        uav.on_ctl(msg, payload)
                except WireError as exc:
                    log(f"bad control message: {exc}")
                    if msg and msg.get("type") == "capture" and "request" in msg:  # fail it now, not at timeout
                        transport.send_up(encode_msg("failed", run=msg.get("run"), request=msg["request"],
                                                     uav=conf.uav_id, reason=f"UAV {conf.uav_id} rejected the capture: {exc}"))
                except Exception as exc:  # report, keep serving
                    import traceback

                    log(traceback.format_exc())
                    transport.send_up(encode_msg("error", uav=conf.uav_id, reason=f"{type(exc).__name__}: {exc}"))

        def data_loop() -> None:
            while True:
                try:
                    sample = data_sub.recv()
                except zenoh.ZError:
                    return
                att = sample.attachment.to_bytes() if sample.attachment else b""
                uav.on_chunk(att, sample.payload.to_bytes())

        def coord_loop() -> None:
            seen = False
            while True:
                try:
                    sample = coord_sub.recv()
                except zenoh.ZError:
                    return
                if sample.kind == zenoh.SampleKind.PUT:
                    seen = True
                elif seen:
                    request_stop("coordinator left the swarm")
                    return

        threads = [threading.Thread(target=f, name=f"uav{conf.uav_id}-{f.__name__}", daemon=True)
                   for f in (ctl_loop, data_loop, coord_loop)]
        for t in threads:
            t.start()
        uav.start()
        try:
            if not _wait(lambda: transport.up.matching, conf.join_timeout_s, stop):
                if not stop.is_set():
                    log(f"no coordinator answered at {', '.join(conf.connect)} within {conf.join_timeout_s:.0f} s")
                    return 3
                return 0
            transport.send_up(encode_msg("hello", uav=conf.uav_id, device=kind.name, pid=os.getpid(),
                                         host=os.uname().nodename, memory_bytes=uav.memory_bytes))
            while not stop.wait(0.25):
                pass
            if conf.verbose:
                log(f"stopping: {why[0] if why else '?'}")
            uav.stop()
            uav.join(2.0)
            if transport.up.matching:
                transport.send_up(encode_msg("bye", uav=conf.uav_id, reason=why[0] if why else "",
                                             stats=uav.stats()))
                time.sleep(0.05)  # let the last message leave before the session closes
        finally:
            uav.stop()
            token.undeclare()
    return 0


def _wait(cond, timeout_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if cond():
            return True
        time.sleep(0.02)
    return cond()
