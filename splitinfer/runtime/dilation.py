"""Choosing the time dilation F: the smallest that keeps the host's per-hop cost small against
the modeled time a request spends per stage.

Under dilation F every modeled second runs F wall seconds (see :mod:`devices.clock`), so a
fixed host cost of h wall seconds per stage (a transport hand-off, a thread wake-up) weighs
h / F against the model. A request whose route has n stages (its jobs and its transfers, as
:func:`splitinfer.core.latency.stages` lists them) and modeled latency L on an idle swarm
(``isolated_s``) can then come out at most 1 + n h / (F L) times its prediction, should none of
those costs be absorbed by the slack of the stage after it. ``auto`` measures h at start-up
(the median round trip coordinator -> worker -> coordinator through the real transport and
the workers' control threads: a leg and a wake-up each way, so it over-counts one stage) and
picks the smallest whole F that keeps that bound under 1 + ``SHARE`` for every request of the
first planned slot, i.e. h / F under ``SHARE`` of the least modeled time per stage, L / n, of
any of them. The probe's p95 round trip bounds the tail the same way: n h_p95 / F under
``TAIL_SHARE`` (10 %) of L; F is the larger of the two. The rest of the target band (median
1.05, p95 1.15) is left to jitter the idle probe does not see. A net's shortest *layer* does not enter: a stage of microseconds
(LeNet's fc3) after one of a millisecond costs the request one h, not a hundred-fold F.

:class:`TimeDilation` owns the sessions' F and the sentence that says why; :class:`WorkerClocks`
owns the probe's round trips to the workers and tells them F once it is chosen.
"""
from __future__ import annotations

import math
import statistics
import time
from typing import Callable

from splitinfer.core.errors import UserError
from splitinfer.core.messages import encode_msg
from splitinfer.runtime.records import percentile

#: Per request, the host's median per-stage cost times its stages must stay under this share of its
#: modeled latency (the median target is 1.05) ...
SHARE = 0.02
#: ... and its p95 cost times its stages under this share (the p95 target is 1.15).
TAIL_SHARE = 0.10
#: The largest F auto picks: beyond it a run takes too long in wall time for what it buys.
MAX_AUTO = 100


def time_per_stage(state, plan) -> tuple[float, int, float] | None:
    """(L / n, n, L) of the planned request with the least modeled time per stage, from the cost
    model's own stage chain (:func:`splitinfer.core.latency.stages`); None without requests."""
    from splitinfer.core.latency import stages
    from splitinfer.core.plan import rate_fn

    rates, e = rate_fn(state, plan.positions), state.mults_per_s()
    best = None
    for r in state.requests:
        chain = stages(state.profile, r.source, plan.routes[r.request_id], e, rates)
        total = sum(s.duration_s for s in chain)
        if chain and total > 0 and (best is None or total / len(chain) < best[0]):
            best = (total / len(chain), len(chain), total)
    return best


def choose(overhead_s: float, per_stage: tuple[float, int, float] | None, share: float = SHARE,
           cap: int = MAX_AUTO, tail_s: float | None = None, tail_share: float = TAIL_SHARE) -> tuple[float, str]:
    """(F, the sentence that says why); ``per_stage`` as :func:`time_per_stage` gives it;
    ``overhead_s`` the probe's median round trip, ``tail_s`` its p95 (None: not bounded)."""
    if per_stage is None or per_stage[0] <= 0:
        return 1.0, "time dilation auto: F = 1 (no request planned)"
    t, n, total = per_stage
    f_med = max(1, math.ceil(overhead_s / (share * t) - 1e-9))
    f_tail = max(1, math.ceil(tail_s / (tail_share * t) - 1e-9)) if tail_s is not None else 1
    f = max(f_med, f_tail)
    tail = f", p95 {tail_s * 1e3:.3f} ms" if tail_s is not None else ""
    head = (f"host per-hop overhead h = {overhead_s * 1e3:.3f} ms median{tail} (measured at start-up); the "
            f"planned request with the least modeled time per stage has {n} stage{'s' if n != 1 else ''} in "
            f"{total * 1e3:.3f} ms ({t * 1e3:.3f} ms each): ")
    bound = f"n h / F under {share:.0%}" + (f" (n h_p95 / F under {tail_share:.0%})" if tail_s is not None else "")
    if f > cap:
        why = (f"F = {cap}, the cap (keeping {bound} would need F = {f}; at F = {cap} n h / F is "
               f"{overhead_s / cap / t:.1%} of its latency)")
    else:
        decides = "" if tail_s is None else (" (the p95 bound decides)" if f_tail > f_med else " (the median bound decides)")
        why = f"F = {f} keeps {bound} of every planned request's modeled latency{decides}"
    return float(min(f, cap)), "time dilation auto: " + head + why


#: Round trips the start-up probe makes (spread over the workers, the first few not counted).
PROBE_ROUND_TRIPS = 40


class TimeDilation:
    """The sessions' F and the sentence that says why it is what it is."""

    def __init__(self, conf, hooks) -> None:
        self._conf = conf  # its time_dilation (asked for: a factor or "auto") and its backend
        self._hooks = hooks
        self._factor = 1.0  # set by check, or chosen after the start-up probe (auto)
        self._why = ""

    @property
    def factor(self) -> float:
        return self._factor

    @property
    def why(self) -> str:
        return self._why

    def check(self, clock: str) -> None:
        """The backend and the asked-for dilation, for a scenario on ``clock``; F when it is fixed."""
        conf = self._conf
        if conf.backend not in ("emulated", "native"):
            raise UserError(f"--backend must be emulated or native, got {conf.backend!r}")
        f = conf.time_dilation
        if f != "auto" and not (isinstance(f, (int, float)) and 1 <= f < 1e6):
            raise UserError(f"--time-dilation must be auto or a factor >= 1, got {f!r}")
        if conf.backend == "native" and clock == "virtual":
            raise UserError("--backend native runs on the wall clock; it cannot use the virtual clock")
        if clock == "virtual" or conf.backend == "native" or f == "auto":
            self._factor = 1.0  # auto: chosen once the slots are planned and the workers measured
        else:
            self._factor = float(f)
            self._why = f"time dilation F = {self._factor:g} (asked for)"

    def reset(self, clock: str) -> None:
        """The asked-for dilation changed (a benchmark compares several on one swarm): check it
        again and forget why the last F was chosen; the next session's reset gives the workers F."""
        self._why = ""
        self.check(clock)

    def choose(self, state, plan, clock: str, clocks: "WorkerClocks") -> None:
        """``--time-dilation auto``: measure, pick F from the first planned slot, say which and why."""
        conf = self._conf
        if conf.time_dilation != "auto" or clock == "virtual" or conf.backend == "native":
            return
        median, p95 = clocks.round_trip()
        self._factor, self._why = choose(median, time_per_stage(state, plan), tail_s=p95)
        self._hooks.phase(self._why)
        clocks.run_at(self._factor)  # the workers' clocks run at F from the first slot on

    def figures_label(self, clock: str) -> str:
        """What the run's figures are: modeled, native, or measured (at F)."""
        if clock == "virtual":
            return "modeled"
        if self._conf.backend == "native":
            return "native"
        return "measured" if self._factor == 1.0 else f"measured at {self._factor:g}x dilation"


class WorkerClocks:
    """The workers' clocks as the coordinator reaches them: the round trip to them, and their F.
    ``alive()`` lists the UAVs in the roster."""

    def __init__(self, swarm, pump, alive: Callable[[], list[int]]) -> None:
        self._swarm = swarm
        self._pump = pump
        self._alive = alive
        self._pongs: list[tuple[int, int, float]] = []  # (uav, n, when it came)

    def pong(self, uav: int, n) -> None:
        self._pongs.append((uav, n, time.monotonic()))

    def round_trip(self, n: int = PROBE_ROUND_TRIPS) -> tuple[float, float]:
        """Median and p95 round trip coordinator -> worker (its control thread) -> coordinator, in
        seconds: one transport leg and one thread wake-up each way, the same costs a hop pays."""
        live = self._alive()
        rtts = []
        for k in range(n + 5):
            u = live[k % len(live)]
            self._pongs = []
            t0 = time.monotonic()
            self._swarm.send(u, encode_msg("ping", n=k))
            self._pump.until(lambda: any(p[1] == k for p in self._pongs), t0 + 5.0)
            got = [p for p in self._pongs if p[1] == k]
            if got and k >= 5:
                rtts.append(got[0][2] - t0)
        if not rtts:
            return 0.0, 0.0
        return statistics.median(rtts), percentile(rtts, 95)

    def run_at(self, f: float) -> None:
        for u in self._alive():
            self._swarm.send(u, encode_msg("dilation", dilation=f))
