"""A UAV's Zenoh side: its publishers (one per peer, BLOCK congestion control) and subscribers.

Data and control use ``CongestionControl.BLOCK`` and reliable delivery, so a slow receiver
slows its sender instead of losing messages; the control subscriber uses a small explicit FIFO.
Every publisher waits (bounded) for a matching subscriber before anything is put on it: a put
made before the receiver is known is lost. Everything put is sealed by the UAV's
:class:`~splitinfer.core.auth.Signer` for its one receiver (AES-GCM under the key of the channel
between this UAV and the receiver: the payload authenticated, the header encrypted).
Payloads of :data:`devices.zconf.SHM_THRESHOLD` bytes and more are written into the process's
shared-memory pool (:class:`devices.shm.ShmPool`) and put from there.
"""
from __future__ import annotations

import threading
import time
from typing import Iterable

from devices.shm import ShmPool
from devices.zconf import WARM_BYTES
from splitinfer.core.keyring import COORD
from splitinfer.core.keys import key_ctl, key_data, key_up
from splitinfer.core.messages import encode_msg

#: The control subscriber's queue depth: small, so BLOCK back-pressure reaches the sender early
#: (data chunks are handled in a callback, see devices.hosted.HostedUav).
CTL_FIFO = 64


class _Pub:
    """A publisher with a lock: radio, compute and control threads may share one."""

    def __init__(self, session, key: str, express: bool) -> None:
        import zenoh

        self.key = key
        self.pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE, express=express)
        self.lock = threading.Lock()

    def put(self, payload, attachment: bytes | None) -> None:
        with self.lock:
            self.pub.put(payload, attachment=attachment)

    @property
    def matching(self) -> bool:
        return bool(self.pub.matching_status.matching)


def wait_matching(pubs: Iterable[_Pub], timeout_s: float) -> list[str]:
    """Wait until every publisher has a subscriber; returns the keys still unmatched."""
    pending = list(pubs)
    deadline = time.monotonic() + timeout_s
    while pending and time.monotonic() < deadline:
        pending = [p for p in pending if not p.matching]
        if pending:
            time.sleep(0.01)
    return [p.key for p in pending]


class ZenohTransport:
    """What :class:`devices.uav.Uav` sends through, for one UAV in one session."""

    def __init__(self, session, swarm: str, uav_id: int, signer, pool: ShmPool | None = None) -> None:
        self.session = session
        self.swarm = swarm
        self.uav_id = uav_id
        self.signer = signer
        self.pool = pool if pool is not None else ShmPool()
        self.up = _Pub(session, key_up(swarm), express=True)
        self.data: dict[int, _Pub] = {}
        self.ctl: dict[int, _Pub] = {}

    def connect_peers(self, peers: Iterable[int], timeout_s: float, wait_for: Iterable[int] | None = None) -> list[str]:
        """Publishers to every other UAV's data and control keys; those of ``wait_for`` (default
        all) matched, bounded."""
        peers = list(peers)
        for k in peers:
            if k == self.uav_id:
                continue
            if k not in self.data:
                self.data[k] = _Pub(self.session, key_data(self.swarm, k), express=True)
                self.ctl[k] = _Pub(self.session, key_ctl(self.swarm, k), express=True)
        wait = set(peers if wait_for is None else wait_for) - {self.uav_id}
        return wait_matching([p for k, p in (*self.data.items(), *self.ctl.items()) if k in wait], timeout_s)

    def reserve(self, largest: int) -> None:
        """Frames of up to ``largest`` bytes will be sent: size the shared-memory pool for them."""
        self.pool.reserve(largest)

    def warm(self, peers: Iterable[int]) -> None:
        """One ``warm`` message with a shared-memory-sized payload to every matched peer: each
        maps this process's shared-memory pool now, not at the first activation (3-8 ms a pair)."""
        blank = bytes(WARM_BYTES)
        for k in peers:
            if k != self.uav_id and k in self.ctl and self.ctl[k].matching:
                self.send_ctl(k, encode_msg("warm", uav=self.uav_id), blank)

    def send_chunk(self, dest: int, header: bytes, payload) -> None:
        payload = bytes(payload)
        seal = self.signer.seal(header, payload, dest)
        self.data[dest].put(self.pool.payload(payload), seal)

    def send_ctl(self, dest: int, message: bytes, payload: bytes | None = None) -> None:
        payload = payload if payload is not None else b""
        seal = self.signer.seal(message, payload, dest)
        self.ctl[dest].put(self.pool.payload(payload), seal)

    def send_up(self, message: bytes, payload: bytes | None = None) -> None:
        payload = payload if payload is not None else b""
        self.up.put(payload, self.signer.seal(message, payload, COORD))
