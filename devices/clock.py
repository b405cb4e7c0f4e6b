"""The two clocks a UAV worker can run on.

Both keep the emulated timeline the same way: every resource (compute, radio) has a free-at
time, a stage starts at max(ready, free-at) and ends after its modeled duration. They differ in
what a wait is:

- :class:`RealClock` (wall seconds, ``time.time()``): waits are slept, so an emulated layer or
  transfer takes its modeled time for real; work that runs past its deadline is late (the
  timeline slips to the real time, nothing is hidden).
- :class:`VirtualClock` (modeled seconds): nothing is slept; durations are added up. Compute
  still runs for real; figures from it are labelled "modeled".
"""
from __future__ import annotations

import time

#: The last stretch of a real wait is spun rather than slept: time.sleep overshoots by ~0.1 ms.
SPIN_S = 0.0002


class RealClock:
    label = "measured"
    virtual = False

    def now(self) -> float:
        return time.time()

    def wait_until(self, t: float) -> None:
        while True:
            left = t - time.time()
            if left <= 0:
                return
            if left > SPIN_S:
                time.sleep(left - SPIN_S)
            # else: spin for the last few hundred microseconds

    def arrival(self, ready_t: float) -> float:
        """When a received frame is ready here: its sender's end time, never later than now.

        The transport's own delivery time (tens of microseconds on one host) is not part of
        the modeled radio; a frame is ready when the emulated transfer ended, or at the latest
        when it arrived (which also guards against a sender whose clock runs ahead).
        """
        return min(ready_t, time.time())

    def finish(self, deadline: float) -> tuple[float, bool]:
        """End a stage due at ``deadline``: wait for it, or report it late. -> (end time, late)."""
        now = time.time()
        if now > deadline:
            return now, True
        self.wait_until(deadline)
        return deadline, False


class VirtualClock:
    label = "modeled"
    virtual = True

    def now(self) -> float:
        return 0.0

    def wait_until(self, t: float) -> None:
        return None

    def arrival(self, ready_t: float) -> float:
        return ready_t

    def finish(self, deadline: float) -> tuple[float, bool]:
        return deadline, False


def make_clock(name: str):
    if name == "real":
        return RealClock()
    if name == "virtual":
        return VirtualClock()
    raise ValueError(f"unknown clock {name!r}")
