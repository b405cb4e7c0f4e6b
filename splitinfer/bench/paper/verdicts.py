"""Whether our numbers agree with the paper's claim, checked over the whole claim.

- :func:`trend`: "more X, less Y" holds only if Y never rises as X grows, over the points the
  code marks feasible (an infeasible point's numbers do not describe a plan the system could
  run), and falls overall; two end points that agree say nothing about the curve between them.
- :func:`order`: "A before B before C" holds only if every pair the paper orders is in that
  order, not just the first.
"""
from __future__ import annotations

from typing import Mapping, Sequence


def trend(values: Sequence[float], feasible: Sequence[bool] | None = None, falling: bool = True,
          rel_tol: float = 1e-9) -> str:
    """"yes" when ``values`` (in the order X grows) never rise (``falling``; never fall otherwise)
    over the feasible points and their last differs from their first in that direction; "no"
    otherwise; "n/a" with fewer than two feasible points."""
    pts = [v for v, ok in zip(values, feasible if feasible is not None else [True] * len(values)) if ok]
    if len(pts) < 2:
        return "n/a"
    sign = 1.0 if falling else -1.0
    steps_ok = all(sign * (b - a) <= rel_tol * max(abs(a), abs(b)) for a, b in zip(pts, pts[1:]))
    return "yes" if steps_ok and sign * (pts[-1] - pts[0]) < 0 else "no"


def order(values: Mapping[str, float | None], stated: Sequence[str]) -> str:
    """"yes" when ``values`` (lower is better) rank the planners exactly as ``stated`` (best
    first), every adjacent pair strictly; "no" when any pair is swapped; "n/a" when one is missing."""
    got = [values.get(name) for name in stated]
    if any(v is None for v in got):
        return "n/a"
    return "yes" if all(a < b for a, b in zip(got, got[1:])) else "no"


def ranking(values: Mapping[str, float | None]) -> str:
    """The planners from lowest to highest value, as a line: "ppo < greedy < static < random"."""
    known = sorted((v, k) for k, v in values.items() if v is not None)
    return " < ".join(k for _, k in known)
