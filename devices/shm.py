"""Large payloads written straight into a shared-memory pool of this process's own.

Put as ``bytes``, a payload of :data:`devices.zconf.SHM_THRESHOLD` bytes or more is copied twice
before it leaves: into a buffer of Zenoh's, then into the session's shared memory. Written into a
buffer of a pool of ours (``zenoh.shm.ShmProvider``) and put as that buffer, it is copied once,
and the pool is small enough (:func:`pool_bytes`) that its pages are reused, and so warm, after a
few frames instead of after the session's 16 MiB. A receiver reads it as from any shared-memory
sample; a link without shared memory (another host, a peer with it off) gets the bytes copied
onto the link by Zenoh itself.

A buffer goes back to the pool when every receiver has dropped its sample; a pool with no free
buffer (a receiver that holds its samples: frozen, or slow) is not waited for: the payload is put
as ``bytes`` as before (:attr:`ShmPool.fallbacks` counts them). The pool's segment is a
``/dev/shm/*.zenoh`` file like the session's, mapped by this process, so the clean-up after a
killed launch (:mod:`devices.cleanup`) removes it with the others.
"""
from __future__ import annotations

import threading

from devices.zconf import SHM_THRESHOLD

#: a pool holds this many of the largest frame it was reserved for ...
POOL_FRAMES = 4
#: ... but no less or more than these
MIN_POOL, MAX_POOL = 2 << 20, 64 << 20


def pool_bytes(largest: int) -> int:
    """The pool's size for frames of at most ``largest`` bytes, in whole MiB."""
    want = min(MAX_POOL, max(MIN_POOL, POOL_FRAMES * largest))
    return -(-want // (1 << 20)) << 20


class ShmPool:
    """What a process puts a large payload as; ``enabled=False`` (the session has shared memory
    off): always the bytes themselves."""

    def __init__(self, enabled: bool = True, threshold: int = SHM_THRESHOLD) -> None:
        self.enabled = enabled
        self.threshold = threshold
        self.size = 0
        self.fallbacks = 0
        self._provider = None
        self._lock = threading.Lock()

    def reserve(self, largest: int) -> None:
        """Make the pool hold :data:`POOL_FRAMES` payloads of ``largest`` bytes (it never shrinks;
        a larger one replaces it: buffers still out keep the old segment alive until dropped)."""
        if not self.enabled or largest < self.threshold:
            return
        size = pool_bytes(largest)
        with self._lock:
            if size > self.size:
                import zenoh

                provider = zenoh.shm.ShmProvider.default_backend(size)
                # its first allocation maps the segment (about 5 ms here), and every page is
                # faulted in when first written: both now, at configure, not in a request's hop
                held, blank = [], bytes(largest)
                try:
                    while len(held) < 2 * POOL_FRAMES:
                        buf = provider.alloc(largest)
                        buf[:] = blank
                        held.append(buf)
                except zenoh.ZError:  # full
                    pass
                del held
                provider.garbage_collect()
                self._provider, self.size = provider, size

    def payload(self, data: bytes):
        """``data`` in a buffer of the pool (a ``zenoh.shm.ZShmMut`` to put), or ``data`` itself:
        below the threshold, with shared memory off, or when the pool has no room for it."""
        if not self.enabled or len(data) < self.threshold:
            return data
        if len(data) > self.size // 2:
            self.reserve(len(data))  # a payload the pool was not reserved for (e.g. the first image)
        import zenoh

        try:
            buf = self._provider.alloc(len(data), policy=zenoh.shm.GarbageCollect())
        except zenoh.ZError:  # every buffer still held by a receiver: not waited for
            with self._lock:  # the process's UAVs send from several threads
                self.fallbacks += 1
            return data
        buf[:] = data
        return buf
