"""Choosing the time dilation F: the smallest that keeps the host's per-hop overhead small.

Under dilation F every modeled second runs F wall seconds (see :mod:`devices.clock`), so a
fixed host cost of h wall seconds per hop weighs h / F against the model. ``auto`` measures h at
start-up (round trips coordinator -> worker -> coordinator through the real transport and the
workers' control threads) and picks the smallest whole F with h / F under ``SHARE`` of the
shortest modeled compute stage of the run's plans (a stage: a request's run of layers on one
UAV; the host's per-hop costs are absorbed in, or slip, the stage that follows them).
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

#: The host's per-hop overhead must stay under this share of the shortest modeled stage.
SHARE = 0.02
#: The largest F auto picks: beyond it a run takes too long in wall time for what it buys.
MAX_AUTO = 100


def shortest_stage_s(profile, routes: Iterable[Sequence[int]], mults_per_s: Mapping[int, float]) -> float | None:
    """The shortest modeled compute stage over these routes (the cost model's own durations)."""
    from splitinfer.latency import segments

    best = None
    for route in routes:
        for uav, layers in segments(route):
            d = sum(profile.layers[j - 1].mults for j in layers) / mults_per_s[uav]
            best = d if best is None else min(best, d)
    return best


def choose(overhead_s: float, stage_s: float | None, share: float = SHARE, cap: int = MAX_AUTO) -> tuple[float, str]:
    """(F, the sentence that says why)."""
    if stage_s is None or stage_s <= 0:
        return 1.0, "time dilation auto: F = 1 (no compute stage planned)"
    need = overhead_s / (share * stage_s)
    f = max(1, math.ceil(need - 1e-9))
    head = (f"host per-hop overhead {overhead_s * 1e3:.3f} ms (measured at start-up), shortest modeled stage "
            f"{stage_s * 1e3:.3f} ms: ")
    if f > cap:
        why = (f"F = {cap}, the cap ({share:.0%} would need F = {f}; at F = {cap} the overhead is "
               f"{overhead_s / cap / stage_s:.1%} of that stage)")
    else:
        why = f"F = {f} keeps the overhead under {share:.0%} of that stage"
    return float(min(f, cap)), "time dilation auto: " + head + why


#: Round trips the start-up probe makes (spread over the workers, the first few not counted).
PROBE_ROUND_TRIPS = 40


class AutoDilation:
    """The start-up probe and the choice; a part of :class:`splitinfer.runtime.coordinator.Coordinator`."""

    def _probe_overhead(self, n: int = PROBE_ROUND_TRIPS) -> float:
        """Median round trip coordinator -> worker (its control thread) -> coordinator, in seconds:
        one transport leg and one thread wake-up each way, the same costs a hop pays."""
        import statistics
        import time

        from splitinfer.wire import encode_msg

        live = [u for u in range(self.s.uavs) if u not in self.lost]
        rtts = []
        for k in range(n + 5):
            u = live[k % len(live)]
            self.pongs = []
            t0 = time.monotonic()
            self.swarm.send(u, encode_msg("ping", n=k))
            self._pump_until(lambda: any(p[1] == k for p in self.pongs), t0 + 5.0)
            got = [p for p in self.pongs if p[1] == k]
            if got and k >= 5:
                rtts.append(got[0][2] - t0)
        return statistics.median(rtts) if rtts else 0.0

    def _choose_dilation(self, routes) -> None:
        """``--time-dilation auto``: measure, pick F, say which and why."""
        if self.conf.time_dilation != "auto" or self.s.clock == "virtual" or self.conf.backend == "native":
            return
        overhead = self._probe_overhead()
        e = {u: k.mults_per_s for u, k in enumerate(self.kinds)}
        self.dilation, self.dilation_why = choose(overhead, shortest_stage_s(self.profile, routes, e))
        self.hooks.phase(self.dilation_why)
        from splitinfer.wire import encode_msg

        for u in range(self.s.uavs):  # the workers' clocks run at F from the first slot on
            if u not in self.lost:
                self.swarm.send(u, encode_msg("dilation", dilation=self.dilation))
