"""What a layer set costs a UAV against its per-slot caps (eqs. 8a, 8b), written once.

Memory (8a): a UAV holding layers for several requests either keeps each distinct layer's
weights once (``memory_mode = "resident"``, what a worker really does) or one copy per request
(``"per_request"``, eq. 8a as written). :func:`added_weight_bytes` is the fact; everything that
counts memory (the constraint check, the planners' ledgers, the MILP's rows, a worker accepting
a slot) calls it or :func:`held_weight_bytes`.

Compute (8b): a UAV's multiplications must stay within ``e_i * slot_s``; sums of many c_j are
compared with the relative tolerance :data:`CAP_TOLERANCE` so rounding never breaks a plan
that is exactly at the cap.

Pure functions of plain numbers: the core, the planners and the workers import this alone.
"""
from __future__ import annotations

from typing import Container, Iterable, Mapping, Sequence

#: Relative slack on the compute cap (8b): ``used <= cap * CAP_TOLERANCE``.
CAP_TOLERANCE = 1 + 1e-12

MEMORY_MODES = ("resident", "per_request")


def per_request(memory_mode: str) -> bool:
    """Whether each request's layers count their own copy of the weights (eq. 8a as written)."""
    return memory_mode == "per_request"


def added_weight_bytes(m_j: int, j: int, held: Container[int], memory_mode: str) -> int:
    """Bytes layer j (weights ``m_j``) adds to a UAV that already holds the layers ``held``."""
    return m_j if per_request(memory_mode) or j not in held else 0


def held_weight_bytes(m: Mapping[int, int] | Sequence[int], layers: Iterable[int], memory_mode: str,
                      held: Iterable[int] = ()) -> int:
    """Weight bytes of ``layers`` (one entry per request's layer) on a UAV already holding ``held``.

    ``m[j]`` is layer j's m_j; the total is the sum of :func:`added_weight_bytes`, layer by layer.
    """
    have = set(held)
    total = 0
    for j in layers:
        total += added_weight_bytes(m[j], j, have, memory_mode)
        have.add(j)
    return total


def within_cap(used: float, cap: float) -> bool:
    """``used`` multiplications fit a compute cap of ``cap`` (8b), up to rounding."""
    return used <= cap * CAP_TOLERANCE
