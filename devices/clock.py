"""The clocks a UAV worker can run on.

All keep the emulated timeline the same way: every resource (compute, radio) has a free-at
time, a stage starts at max(ready, free-at) and ends after its modeled duration. They differ in
what a wait is:

- :class:`RealClock` (emulated seconds on the wall clock, ``time.time()``): waits are slept, so
  an emulated layer or transfer takes its modeled time for real; work that runs past its
  deadline is late (the timeline slips to the real time, nothing is hidden). With a *time
  dilation* F (time-warped emulation: Gupta et al., NSDI 2006) every modeled second lasts F wall
  seconds and every wall duration it reads is divided by F: ``now()`` is ``time.time() / F``,
  so the host's fixed costs (thread wake-ups, transport hand-offs) shrink F-fold against the
  model while the model itself is unchanged. Figures are "measured at F x dilation".
- :class:`VirtualClock` (modeled seconds): nothing is slept; durations are added up. Compute
  still runs for real; figures from it are labelled "modeled".
- :class:`NativeClock` (wall seconds, no emulation): no throttle and no pacing; a stage starts
  when the host gets to it and ends when the host is done. On real boards this is the real
  latency; on one host it is the runtime's own cost.
"""
from __future__ import annotations

import time

#: The last stretch of a real wait may be spun rather than slept: time.sleep overshoots by ~0.1 ms.
SPIN_S = 0.0002


class RealClock:
    virtual = False
    paced = True

    def __init__(self, dilation: float = 1.0, spin_s: float = SPIN_S) -> None:
        if not dilation >= 1.0:
            raise ValueError(f"time dilation must be >= 1, got {dilation}")
        self.dilation = float(dilation)
        self.spin_s = float(spin_s)

    @property
    def label(self) -> str:
        return "measured" if self.dilation == 1.0 else f"measured at {self.dilation:g}x dilation"

    def now(self) -> float:
        """Emulated seconds: wall seconds / F."""
        return time.time() / self.dilation

    def host_s(self, wall_s: float) -> float:
        """A wall-clock duration the host really took, in emulated seconds."""
        return wall_s / self.dilation

    def wait_until(self, t: float) -> None:
        wall = t * self.dilation
        spin = self.spin_s
        while True:
            left = wall - time.time()
            if left <= 0:
                return
            if left > spin:
                time.sleep(left - spin)
            # else: spin for the last stretch

    def begin(self, modeled_start: float) -> float:
        """When a stage starts on the emulated timeline: as the model says."""
        return modeled_start

    def arrival(self, ready_t: float) -> float:
        """When a received frame is ready here: its sender's end time, never later than now.

        The transport's own delivery time (tens of microseconds on one host) is not part of
        the modeled radio; a frame is ready when the emulated transfer ended, or at the latest
        when it arrived (which also guards against a sender whose clock runs ahead). How late
        it really arrived is recorded on the hop (``arrived``, ``lag_s``): absorbed, not hidden.
        """
        return min(ready_t, self.now())

    def finish(self, deadline: float) -> tuple[float, bool]:
        """End a stage due at ``deadline``: wait for it, or report it late. -> (end time, late)."""
        now = self.now()
        if now > deadline:
            return now, True
        self.wait_until(deadline)
        return deadline, False


class _Undilated:
    """What the clocks without dilation share: wall durations are taken as they are, nothing is slept."""

    dilation = 1.0

    def host_s(self, wall_s: float) -> float:
        return wall_s

    def wait_until(self, t: float) -> None:
        return None


class VirtualClock(_Undilated):
    label = "modeled"
    virtual = True
    paced = True

    def now(self) -> float:
        return 0.0

    def begin(self, modeled_start: float) -> float:
        return modeled_start

    def arrival(self, ready_t: float) -> float:
        return ready_t

    def finish(self, deadline: float) -> tuple[float, bool]:
        return deadline, False


class NativeClock(_Undilated):
    """No emulation: nothing waits for a modeled duration; stages take what the host takes."""

    label = "native"
    virtual = False
    paced = False

    def now(self) -> float:
        return time.time()

    def begin(self, modeled_start: float) -> float:
        return max(modeled_start, time.time())

    def arrival(self, ready_t: float) -> float:
        return time.time()

    def finish(self, deadline: float) -> tuple[float, bool]:
        return time.time(), False


def make_clock(name: str, dilation: float = 1.0, spin_s: float = SPIN_S):
    """``real`` (optionally dilated), ``virtual`` or ``native``."""
    if name == "real":
        return RealClock(dilation, spin_s)
    if name == "virtual":
        return VirtualClock()
    if name == "native":
        return NativeClock()
    raise ValueError(f"unknown clock {name!r}")
