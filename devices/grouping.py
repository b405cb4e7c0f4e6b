"""Which UAVs share a worker process: :func:`plan_groups`.

A *group* is one worker process hosting one or more UAVs (:class:`devices.workerconf.WorkerConfig`).
Unless the caller fixes ``uavs_per_process``, the rule takes as few processes as keep every core
busy and fit the memory available now: more processes than that only add Zenoh sessions (a full
mesh) and private memory, not compute, on a small machine.
"""
from __future__ import annotations

import math
import os
from typing import Sequence

from devices.memory import available_bytes

#: Worker processes per core before UAVs start sharing processes.
PROCESSES_PER_CORE = 4
#: Planning figure for one forked worker process's own memory (PSS, LeNet, 1 UAV; measured
#: ~60-90 MB here by benchmarks/startup.py), and for each further UAV it hosts.
PROCESS_BYTES = 120 << 20
UAV_BYTES = 8 << 20
#: Share of the memory available now that the workers may plan to use.
MEMORY_SHARE = 0.5
#: What the rule assumes is available where the host does not say (no /proc/meminfo).
UNKNOWN_AVAILABLE_BYTES = 4 << 30


def plan_groups(uavs: Sequence[int], uavs_per_process: int | None = None, cores: int | None = None,
                memory_bytes: int | None = None) -> list[list[int]]:
    """Split ``uavs`` into worker processes: ``uavs_per_process`` each if given, else as few
    processes as keep every core busy (``PROCESSES_PER_CORE`` per core) and fit the memory."""
    uavs = list(uavs)
    if not uavs:
        return []
    if uavs_per_process is None:
        cores = cores or os.cpu_count() or 1
        if memory_bytes is None:
            available = available_bytes()
            memory_bytes = UNKNOWN_AVAILABLE_BYTES if available is None else available
        budget = memory_bytes * MEMORY_SHARE
        fit = max(1, int((budget - len(uavs) * UAV_BYTES) // PROCESS_BYTES))
        n_procs = max(1, min(len(uavs), PROCESSES_PER_CORE * cores, fit))
    else:
        n_procs = math.ceil(len(uavs) / uavs_per_process)
    # contiguous, as even as possible: sizes differ by at most one
    size, extra = divmod(len(uavs), n_procs)
    groups, i = [], 0
    for g in range(n_procs):
        n = size + (g < extra)
        groups.append(uavs[i:i + n])
        i += n
    return groups
