"""What a UAV host's install takes: disk, and a worker's resident memory, light against full.

The light install is ``pip install splitinfer`` (the core ``dependencies``), the full one
``pip install 'splitinfer[all]'`` (training, the solver, figures, LoadGen, the dashboard). Both
are made as virtual environments of exactly their dependency closure, linked from the
distributions installed here (:mod:`benchmarks.light_env`: the same versions, PyPI's builds,
torch's with its CUDA libraries). Disk is the bytes of every file those distributions installed
plus splitinfer's own packages. Memory: in each environment, ``splitinfer launch --net lenet
--uavs 2 --start-method spawn`` (each worker a fresh interpreter, nothing shared with a fork
server), the most RSS and PSS any worker held, as the summary reports them.

    python -m benchmarks.install_footprint

Not a test: memory depends on the host; disk on what PyPI ships for this platform.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INSTALLS = {"light": (), "full": ("all",)}
#: the largest parts, named in the table
HEAVY = {"torch": ("torch",), "CUDA libraries and triton": ("nvidia-", "cuda-", "triton")}


def disk(extras: tuple[str, ...]) -> dict:
    from benchmarks.light_env import closure, disk_bytes, package_bytes, requirements

    dists = closure(requirements(extras))
    parts = {label: disk_bytes({n: d for n, d in dists.items() if n.startswith(prefixes)})
             for label, prefixes in HEAVY.items()}
    return {"distributions": len(dists), "bytes": disk_bytes(dists) + package_bytes(), **parts}


def worker_memory(python: Path, repeats: int) -> dict:
    """Most RSS and PSS of a spawned worker in ``python``'s environment, median over ``repeats`` runs."""
    rss, pss = [], []
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    for _ in range(repeats):
        proc = subprocess.run([str(python.parent / "splitinfer"), "launch", "--net", "lenet", "--uavs", "2",
                               "--requests", "4", "--slots", "1", "--start-method", "spawn", "--json"],
                              capture_output=True, text=True, env=env, cwd="/", timeout=300)
        if proc.returncode != 0:
            raise RuntimeError(f"launch failed in {python}: {proc.stderr[-2000:]}")
        memory = json.loads(proc.stdout)["memory"].values()
        rss.append(max(m["rss_bytes"] for m in memory))
        pss.append(max(m["pss_bytes"] for m in memory))
    return {"rss_bytes": statistics.median(rss), "pss_bytes": statistics.median(pss)}


def main(argv: list[str] | None = None) -> int:
    import argparse

    from benchmarks._results import Measurement, table, update_section
    from benchmarks.light_env import build

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="launches per install for the memory figure")
    ap.add_argument("--no-write", action="store_true", help="print the table, leave RESULTS.md alone")
    a = ap.parse_args(argv)
    m = Measurement()
    rows, figures = [], {}
    with tempfile.TemporaryDirectory(prefix="splitinfer-footprint-") as tmp:
        for name, extras in INSTALLS.items():
            python = build(Path(tmp) / name, extras)
            figures[name] = {**disk(extras), **worker_memory(python, a.repeats)}
    rec = m.stop()
    for name, f in figures.items():
        rows.append([f"`pip install {'splitinfer' if name == 'light' else repr('splitinfer[all]')}`",
                     f["distributions"], f"{f['bytes'] / 1e9:.2f} GB", f"{f['torch'] / 1e9:.2f} GB",
                     f"{f['CUDA libraries and triton'] / 1e9:.2f} GB",
                     f"{f['rss_bytes'] / 2**20:.0f} MiB", f"{f['pss_bytes'] / 2**20:.0f} MiB"])
    light, full = figures["light"], figures["full"]
    text = ("Each install as a virtual environment of exactly its dependency closure (PyPI's builds for "
            f"{sys.platform}, Python {sys.version_info.major}.{sys.version_info.minor}; torch is PyPI's CUDA "
            "build, which pulls the CUDA libraries and triton). Disk: the files the distributions installed plus "
            "splitinfer's own packages. Worker memory: `splitinfer launch --net lenet --uavs 2 --start-method "
            f"spawn` in that environment, the most RSS and PSS a worker held (median of {a.repeats} "
            f"run{'s' if a.repeats != 1 else ''}). "
            f"The extras add {(full['bytes'] - light['bytes']) / 1e6:.0f} MB of disk and "
            f"{round((full['rss_bytes'] - light['rss_bytes']) / 2**20):+d} MiB to a worker's RSS: a worker imports "
            "none of them. PyTorch's CPU-only builds (its own index) would drop the CUDA libraries; they were "
            "not reachable from this machine, so no figure here is for them, and CI does not test them.\n\n"
            + table(["install", "distributions", "disk", "of it torch", "of it CUDA libraries, triton",
                     "worker RSS", "worker PSS"], rows))
    print(text)
    if not a.no_write:
        update_section("install_footprint", text, measured=[rec])
    return 0


if __name__ == "__main__":
    sys.exit(main())
