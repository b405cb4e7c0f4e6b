"""New routes for a slot's requests when UAVs leave mid-slot, scored by the one cost model.

The slot's positions stay (UAVs do not move mid-slot); each affected request keeps the layers
already computed (``keep``) and gets the cheapest suffix over the living UAVs by
:func:`splitinfer.core.latency.isolated_s`, among: the old suffix with each lost UAV replaced by
one living UAV, or the whole suffix on one living UAV. A candidate must fit the weight budget
each UAV reported, counting the layers it already holds this slot.
"""
from __future__ import annotations

from typing import Mapping, Sequence

from splitinfer.core.costs import NetProfile
from splitinfer.core.latency import isolated_s


def reroute(profile: NetProfile, source: int, route: Sequence[int], keep: int, alive: Sequence[int],
            mults_per_s: Mapping[int, float], rate_bps, memory: Mapping[int, int],
            holds: Mapping[int, set[int]]) -> tuple[int, ...] | None:
    """The cheapest route that keeps ``route[:keep]`` and puts layers ``keep+1..`` on ``alive``
    UAVs within their memory; None if no candidate fits. ``source`` is the capturing UAV (for
    ``keep == 0`` a living one: the request restarts there)."""
    prefix, suffix = tuple(route[:keep]), tuple(route[keep:])
    candidates = set()
    for u in alive:
        candidates.add(prefix + tuple(x if x in alive else u for x in suffix))
        candidates.add(prefix + (u,) * len(suffix))
    fits = [c for c in candidates if all(x in alive for x in c[keep:]) and _fits(profile, c, keep, memory, holds)]
    if not fits:
        return None
    return min(fits, key=lambda c: (isolated_s(profile, source, c, mults_per_s, rate_bps), c))


def _fits(profile: NetProfile, route: tuple[int, ...], keep: int, memory: Mapping[int, int],
          holds: Mapping[int, set[int]]) -> bool:
    need: dict[int, set[int]] = {}
    for j, u in enumerate(route[keep:], start=keep + 1):
        need.setdefault(u, set(holds.get(u, ()))).add(j)
    return all(sum(profile.layers[j - 1].weight_bytes for j in layers) <= memory[u] for u, layers in need.items())
