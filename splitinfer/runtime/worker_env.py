"""The environment a worker process runs in, written once for ``launch`` and ``splitinfer worker``.

glibc's malloc reads these at process start only; they keep 1-4 MB activations off the
mmap/trim churn (DESIGN.md §4). Importing this module pulls in nothing.
"""

MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": "67108864", "MALLOC_TRIM_THRESHOLD_": "268435456"}
