"""What one UAV counts: a :class:`Counters` record, reported in its stats and its ``bye``.

The UAV makes one record and gives it to each of its parts at construction; each part adds to
its own fields alone (the comments below say whose), so no count is kept twice.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Counters:
    jobs: int = 0  # compute: jobs run ...
    layers: int = 0  # ... and the layers in them
    overruns: int = 0  # compute: layers the host took longer on than the emulated device
    overrun_s: float = 0.0
    late_jobs: int = 0  # compute: jobs that ended past their modeled end
    late_transfers: int = 0  # radio: transfers whose last chunk left past their modeled end
    bytes_sent: int = 0  # radio
    bytes_received: int = 0  # receiver
    frames_sent: int = 0  # radio
    frames_received: int = 0  # receiver
    rejected_frames: int = 0  # receiver
    stale_frames: int = 0  # receiver: another run's, or another UAV's
    duplicate_jobs: int = 0  # compute: a second copy of a rerouted request's stage, dropped
    paced_s: float = 0.0  # radio: seconds it waited to release chunks at rho (0 when the kernel shapes)

    def to_json(self) -> dict:
        return dict(self.__dict__)
