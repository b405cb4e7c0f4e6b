"""The worker process: a group of emulated UAVs sharing one Zenoh session, until told to stop.

``main(conf)`` opens the session (``with`` block, so it closes on every exit path) and hosts
each UAV of ``conf.uavs`` (a :class:`devices.workerconf.WorkerConfig`) as its own
:class:`devices.hosted.HostedUav`, which a UAV's subscribers, seals and leaving belong to.

The process serves until all its UAVs have left, SIGTERM/SIGINT, its parent process ending (a
worker that ``launch`` or its fork server started; watched from the worker's first line, so one
still importing torch exits too, see :mod:`devices.parentwatch`), or the coordinator's liveliness token
staying away longer than ``grace_s`` (the coordinator died: nothing is left running). A token
that comes back within the grace (this worker was frozen, or its link dropped) gets a fresh
hello from every UAV: they rejoin.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

from devices.hosted import HostedUav
from devices.workerconf import WorkerConfig
from splitinfer.core.keys import key_coord, run_from_key
from splitinfer.core.wire import WireError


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
    from devices.zacl import login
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

    with open_session(conf.listen, conf.connect, None, conf.lease_s, conf.shared_memory, mode=conf.mode,
                      **login(conf.credential, conf.swarm, conf.mode)) as session:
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
