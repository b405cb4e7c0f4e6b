"""What a worker removes when the process that started it died without cleaning up (SIGKILL).

The coordinator owns the workers' log folder and Zenoh's shared-memory segments of its session;
killed, it cannot remove them, so the workers that notice it is gone do: the log folder (its
path is in their environment) and every ``/dev/shm/*.zenoh`` segment that no living process
maps any more (Zenoh maps a segment for as long as its session lives, so an unmapped one is
garbage; young ones are left alone in case their creator has not mapped them yet).
"""
from __future__ import annotations

import functools
import glob
import os
import shutil
import time

SHM_GLOB = "/dev/shm/*.zenoh"
#: an unmapped segment younger than this may be one its creator has not mapped yet: left alone
YOUNG_SHM_S = 2.0


def mapped_files(skip_self: bool = False) -> set[str]:
    """Paths mapped by any process this user can see (but this one, with ``skip_self``)."""
    seen: set[str] = set()
    me = f"/proc/{os.getpid()}/maps"
    for maps in glob.glob("/proc/[0-9]*/maps"):
        if skip_self and maps == me:
            continue
        try:
            with open(maps) as fh:
                for line in fh:
                    if "/dev/shm/" in line:
                        seen.add(line.split(None, 5)[-1].strip().removesuffix(" (deleted)"))
        except OSError:
            continue
    return seen


def remove_orphan_shm(min_age_s: float = YOUNG_SHM_S) -> list[str]:
    """Remove Zenoh segments nobody maps, older than ``min_age_s``; the paths removed."""
    now = time.time()
    candidates = []
    for path in glob.glob(SHM_GLOB):
        try:
            if now - os.stat(path).st_mtime >= min_age_s:
                candidates.append(path)
        except OSError:
            continue
    if not candidates:
        return []
    mapped = mapped_files()
    removed = []
    for path in candidates:
        if path not in mapped:
            try:
                os.unlink(path)
                removed.append(path)
            except OSError:
                pass
    return removed


def remove_orphan_shm_settled() -> None:
    """After a kill: the orphans now, and once more when the young ones are old enough to tell
    (the dead launch wrote or grew its segments until it died, so they look young for a while)."""
    remove_orphan_shm()
    now = time.time()
    young = False
    for path in glob.glob(SHM_GLOB):
        try:
            young |= now - os.stat(path).st_mtime < YOUNG_SHM_S
        except OSError:
            continue
    if young:
        time.sleep(YOUNG_SHM_S)
        remove_orphan_shm()


def own_segments(pid: int | str = "self") -> set[str]:
    """Zenoh segments a process maps (its own, and peers' it read from)."""
    try:
        with open(f"/proc/{pid}/maps") as fh:
            return {ln.split()[-1] for ln in fh if ln.rstrip().endswith(".zenoh")}
    except OSError:
        return set()


def remove_segments(paths, only_unmapped: bool, skip_self: bool = False) -> None:
    """Unlink ``paths`` (all of them, or those no process maps any more; with ``skip_self``, this
    process's own mappings do not count: a closed Zenoh session keeps its segment mapped until
    the process exits)."""
    paths = set(paths)
    if only_unmapped:
        paths -= mapped_files(skip_self)
    for path in paths:
        try:
            os.unlink(path)
        except OSError:
            pass


def remove_logdir(path: str | None) -> None:
    """The launch's worker log folder (only a ``splitinfer-workers-*`` folder in the temp dir)."""
    if path and os.path.basename(os.path.normpath(path)).startswith("splitinfer-workers-"):
        shutil.rmtree(path, ignore_errors=True)


@functools.cache  # once per process
def remove_own_segments_at_exit() -> None:
    """At exit, unlink the Zenoh segments this process maps that no other process maps (Zenoh
    leaves them behind; before exit a later session of this process may still need its own)."""
    import atexit

    atexit.register(lambda: remove_segments(own_segments(), only_unmapped=True, skip_self=True))
