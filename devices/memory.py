"""Memory a worker really holds: the bytes of its weight tensors, and its process's RSS and PSS.

The cost model's m_j is bookkeeping (parameters x 4 bytes); this is what the process holds. PSS
(``/proc/self/smaps_rollup``) counts a page shared by k processes as 1/k, so workers forked
from one parent are not charged k times for the same copy-on-write pages; RSS charges each.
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
