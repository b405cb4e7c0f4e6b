"""The environment a worker process starts with: what ``launch``'s launchers set and
``splitinfer worker`` reads.

- :data:`MALLOC_ENV`: glibc malloc settings that keep 1-4 MB activations off the mmap/trim
  churn. malloc reads them at process start only, so every worker process (and the fork server)
  starts with them, and ``splitinfer worker`` started without them starts itself again with them;
- :data:`PARENT_ENV`: the pid of the process that started the worker, which exits as soon as
  that process is gone (:mod:`devices.parentwatch`);
- :data:`LOGDIR_ENV`: the workers' log folder, which whoever outlives a killed launch removes
  (nobody else is left to).

The swarm's master secret (``$SPLITINFER_SECRET``) is not passed on: a worker gets its own
UAVs' credential instead (:mod:`splitinfer.core.credential`).

Importing this module pulls in nothing heavy.
"""
from __future__ import annotations

import os
from pathlib import Path

MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": "67108864", "MALLOC_TRIM_THRESHOLD_": "268435456"}
PARENT_ENV = "SPLITINFER_PARENT"
LOGDIR_ENV = "SPLITINFER_LOGDIR"


def worker_env() -> dict[str, str]:
    """The environment of a worker: this one less the master secret, the malloc settings, and this
    source tree importable."""
    from splitinfer.core.secret import ENV as SECRET_ENV

    root = Path(__file__).resolve().parents[1]
    path = os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])])
    env = {k: v for k, v in os.environ.items() if k != SECRET_ENV}
    return {**env, **MALLOC_ENV, "PYTHONPATH": path}
