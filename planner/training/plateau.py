"""Where a reward curve stops moving: the one plateau detector behind ``splitinfer train``, its
reward-curve figure and the paper suite's training runs.

Episode returns are noisy (on the paper's MDP their spread is about half their mean), so a fixed
band around the final level either finds no plateau, the noise alone leaving it, or finds one
while the curve still climbs. Here the question is put to the returns themselves: from which
step on does a straight line fitted to every later return gain no more than its own noise, and
do the first returns of that stretch already sit at the last ones' level (a line fitted over a
knee hides a short climb at its start)? A curve still climbing at its end has no such step.
"""
from __future__ import annotations

import numpy as np

#: a tail's fitted gain counts as flat within this many of its standard errors ...
SIGMAS = 2.0
#: ... or within this share of the tail's mean level, whichever is wider
REL_FLOOR = 0.02
#: the fewest episodes a plateau is looked for in
MIN_EPISODES = 20
#: candidate starts of the flat tail tried, evenly spaced over the episodes
CANDIDATES = 200


def tail_gain(t: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    """Least-squares line through returns ``r`` at timesteps ``t``: its gain from the first to the
    last timestep, and that gain's standard error."""
    dt = t - t.mean()
    sxx = float(dt @ dt)
    if sxx == 0.0:
        return 0.0, 0.0
    slope = float(dt @ (r - r.mean())) / sxx
    resid = r - r.mean() - slope * dt
    se_slope = np.sqrt(float(resid @ resid) / max(1, len(r) - 2) / sxx)
    span = float(t[-1] - t[0])
    return slope * span, se_slope * span


def plateau_step(curve: list[tuple[int, float, int]], sigmas: float = SIGMAS,
                 rel_floor: float = REL_FLOOR) -> int | None:
    """The first timestep from which the episode returns are flat to the end of ``curve``. Flat:
    the line fitted to them gains at most ``sigmas`` standard errors, and the mean of their first
    window (a tenth of the episodes, at least 10) lies within ``sigmas`` standard errors of the
    difference from the last window's mean; each band at least ``rel_floor`` of the level.
    ``curve``: (timestep, episode return, episode length) per finished episode, in order. None
    with fewer than :data:`MIN_EPISODES` episodes, or when no tail of at least a window is flat
    (the curve still moves at its end)."""
    if len(curve) < MIN_EPISODES:
        return None
    t = np.array([c[0] for c in curve], float)
    r = np.array([c[1] for c in curve], float)
    w = max(10, len(r) // 10)
    last = r[-w:]
    se_diff = np.sqrt(2.0) * float(np.std(last, ddof=1)) / np.sqrt(w)  # of two window means
    floor = rel_floor * abs(float(last.mean()))
    for k in np.unique(np.linspace(0, len(r) - w, CANDIDATES).astype(int)):
        gain, se = tail_gain(t[k:], r[k:])
        level = abs(float(r[k:k + w].mean() - last.mean()))
        if abs(gain) <= max(sigmas * se, floor) and level <= max(sigmas * se_diff, floor):
            return int(t[k])
    return None
