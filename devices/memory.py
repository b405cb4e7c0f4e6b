"""Memory a worker really holds (the bytes of its weight tensors, its process's RSS and PSS), and
what the host has available.

The cost model's m_j is bookkeeping (parameters x 4 bytes); this is what the process holds. PSS
(``/proc/self/smaps_rollup``) counts a page shared by k processes as 1/k, so workers forked
from one parent are not charged k times for the same copy-on-write pages; RSS charges each.

:func:`one_malloc_arena` keeps a worker's freed buffers' pages warm for the next frame.
"""
from __future__ import annotations

from typing import Any, Iterable


def tensor_bytes_held(units: Iterable[Any]) -> int:
    """Bytes of every parameter and buffer of these modules (each storage counted once)."""
    seen: set[int] = set()
    total = 0
    for unit in units:
        for t in (*unit.parameters(), *unit.buffers()):
            storage = t.untyped_storage()
            key = storage.data_ptr()
            if key in seen or storage.nbytes() == 0:
                continue
            seen.add(key)
            total += storage.nbytes()
    return total


def process_memory() -> dict[str, int | None]:
    """This process's resident and proportional set sizes in bytes (None where unreadable)."""
    out: dict[str, int | None] = {"rss_bytes": None, "pss_bytes": None}
    try:
        with open("/proc/self/smaps_rollup") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key in ("Rss", "Pss"):
                    out[f"{key.lower()}_bytes"] = int(rest.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return out


def available_bytes() -> int | None:
    """What the host has available now (``MemAvailable`` in /proc/meminfo), None where unreadable."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


#: glibc's mallopt parameter for the number of malloc arenas
_M_ARENA_MAX = -8


def one_malloc_arena() -> bool:
    """Make every thread of this process allocate from one malloc arena (glibc; elsewhere a no-op,
    False).

    A received activation is copied out of shared memory by whichever Zenoh thread serves the
    sender's link, and freed by the compute thread once its layer ran. With glibc's default of an
    arena per thread, the next frame's buffer comes from another arena than the one the last was
    returned to, so each 0.6 MB frame faulted in ~150 fresh pages (about 0.3 ms here); from one
    arena it reuses the freed one. A worker's few threads hardly contend for it. Call it before
    threads start: a thread keeps the arena it first allocated from."""
    import ctypes

    try:
        return bool(ctypes.CDLL(None).mallopt(_M_ARENA_MAX, 1))
    except (OSError, AttributeError):
        return False
