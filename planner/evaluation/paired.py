"""A paired comparison of two policies on the same held-out slots, with a 95 % interval.

Each slot is planned by both policies (their own plans, no search); the per-slot difference of
mean queued latency per request (``a - b``) is averaged, and its 95 % interval is the normal
one, mean +- 1.96 standard errors (200 slots by default: the t and normal quantiles differ by
under 1 %). ``b`` is better where the whole interval lies above zero.
"""
from __future__ import annotations

import numpy as np

from planner.policy.serving import served_total


def per_slot_means(policy, slots) -> np.ndarray:
    """Mean queued latency per request of ``policy``'s own plan of each slot (seconds)."""
    return np.array([served_total(policy, st) / max(len(st.requests), 1) for st in slots])


def paired(a, b, slots) -> dict:
    """``a`` against ``b`` on ``slots``: the means, the mean difference ``a - b`` and its 95 % interval
    (seconds and relative to ``a``'s mean), and on how many slots ``b`` was lower, equal, higher."""
    return compare(per_slot_means(a, slots), per_slot_means(b, slots))


def compare(xa: np.ndarray, xb: np.ndarray) -> dict:
    """:func:`paired`'s figures from two planners' per-slot means on the same slots."""
    d = xa - xb
    half = 1.96 * float(d.std(ddof=1)) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
    mean_a = float(xa.mean())
    return {"slots": len(d), "a_mean_s": mean_a, "b_mean_s": float(xb.mean()), "diff_s": float(d.mean()),
            "ci95_s": [float(d.mean()) - half, float(d.mean()) + half],
            "rel": float(d.mean()) / mean_a, "rel_ci95": [(float(d.mean()) - half) / mean_a,
                                                          (float(d.mean()) + half) / mean_a],
            "b_lower": int((d > 1e-15).sum()), "equal": int((np.abs(d) <= 1e-15).sum()),
            "b_higher": int((d < -1e-15).sum())}


def describe(r: dict, a: str, b: str, unit_ms: bool) -> str:
    """One line: "b is 1.2 % lower than a (95 % interval 0.8 to 1.6 %; lower on 120, equal 30, higher 50 of 200 slots)"."""
    scale, unit = (1e3, "ms") if unit_ms else (1.0, "s")
    lo, hi = (-100 * x for x in reversed(r["rel_ci95"]))
    sign = "lower" if r["diff_s"] > 0 else "higher"
    return (f"{b} {scale * r['b_mean_s']:.4g} {unit} against {a} {scale * r['a_mean_s']:.4g} {unit} per request: "
            f"{abs(100 * r['rel']):.2f} % {sign} (95 % interval of {b} - {a}: {lo:+.2f} to {hi:+.2f} %; "
            f"{b} lower on {r['b_lower']}, equal on {r['equal']}, higher on {r['b_higher']} of {r['slots']} held-out slots)")
