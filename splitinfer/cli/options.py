"""Option bundles shared by subcommands, and their one conversion into a :class:`Scenario`."""
from __future__ import annotations

import argparse
import math
from typing import Any

from splitinfer.config import DEVICE_KINDS, PRESETS, Scenario, parse_set_args, resolve_scenario
from splitinfer.errors import UserError
from splitinfer.nets import NET_NAMES


def add_net_option(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    parser.add_argument("--net", choices=NET_NAMES, default=default, help="CNN to split")


def add_scenario_options(parser: argparse.ArgumentParser, net_default: str | None = None) -> None:
    """Flags for what users vary in a scenario; ``--config``/``--set`` reach every other setting."""
    g = parser.add_argument_group("scenario")
    add_net_option(g, net_default)
    g.add_argument("--uavs", type=int, help="number of UAVs in the swarm")
    g.add_argument("--grid", metavar="ROWSxCOLS", help="grid of cells, e.g. 5x5")
    g.add_argument("--cell-m", type=float, help="cell side in metres")
    g.add_argument("--hot-cells", metavar="N|C1,C2,..",
                   help="number of hot cells (placed from the seed) or a list of cell indices")
    g.add_argument("--devices", metavar="KIND,..",
                   help=f"device kinds cycled over the UAVs ({', '.join(DEVICE_KINDS)})")
    g.add_argument("--requests", type=int, help="total requests over the run")
    g.add_argument("--rate", type=float, metavar="PER_UAV_PER_S",
                   help="Poisson request rate per UAV per second (instead of --requests)")
    g.add_argument("--slots", type=int, help="number of time slots")
    g.add_argument("--slot-s", type=float, help="slot length in seconds (compute cap e_i * slot)")
    g.add_argument("--preset", choices=list(PRESETS), default="default",
                   help="default: 20 MHz, real clock; paper: Table 2 as written (1 kHz), virtual clock")
    g.add_argument("--interference", type=float, metavar="ACTIVITY",
                   help="add an SINR term: each other UAV transmits this fraction of the time")
    g.add_argument("--mobility", type=int, metavar="CELLS", help="most cells a UAV moves per slot (0 = any)")
    g.add_argument("--weights", metavar="FILE", help="state dict in torchvision's format")
    g.add_argument("--seed", type=int, help="seed for weights, workload and planners")
    g.add_argument("--config", metavar="FILE.toml", help="scenario settings from a TOML file")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any setting, e.g. --set channel.bandwidth_hz=5e6 (repeatable)")


def _grid_overrides(text: str) -> dict[str, Any]:
    rows, sep, cols = text.lower().partition("x")
    if not sep or not rows.isdigit() or not cols.isdigit():
        raise UserError(f"--grid takes ROWSxCOLS, e.g. 5x5, got {text!r}")
    return {"grid.rows": int(rows), "grid.cols": int(cols)}


def scenario_from_args(args: argparse.Namespace, base: Scenario | None = None) -> Scenario:
    """Preset, then --config, then the flags, then --set: later wins."""
    o: dict[str, Any] = {}
    simple = {"net": "net", "uavs": "uavs", "cell_m": "grid.cell_m", "requests": "requests",
              "slots": "slots", "slot_s": "slot_s", "interference": "channel.interference_activity",
              "mobility": "mobility_cells", "weights": "weights", "seed": "seed", "devices": "devices"}
    for attr, key in simple.items():
        if getattr(args, attr, None) is not None:
            o[key] = getattr(args, attr)
    if getattr(args, "grid", None):
        o.update(_grid_overrides(args.grid))
    hot = getattr(args, "hot_cells", None)
    if hot is not None:
        if hot.strip().isdigit():
            o["n_hot_cells"] = int(hot)
            o["hot_cells"] = ""
        else:
            o["hot_cells"] = hot
    o.update(parse_set_args(getattr(args, "set", []) or []))
    scenario = resolve_scenario(getattr(args, "preset", "default") or "default",
                                getattr(args, "config", None), o, base)
    rate = getattr(args, "rate", None)
    if rate is not None:
        scenario = _with_poisson_count(scenario, rate)
    return scenario


def _with_poisson_count(s: Scenario, rate: float) -> Scenario:
    import dataclasses

    import numpy as np

    mean = rate * s.uavs * s.slots * s.slot_s
    if not (rate >= 0 and math.isfinite(mean) and mean < 1e7):
        raise UserError(f"--rate must be >= 0 and give fewer than 10 million requests, got {rate}")
    count = int(np.random.default_rng([s.seed, 7]).poisson(mean))
    return dataclasses.replace(s, requests=count)


def writable_path(path: str | None, flag: str = "--out") -> None:
    """Fail before the work, not after it, when results could not be written."""
    import os

    if path is None:
        return
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK) or os.path.isdir(path):
        raise UserError(f"{flag}: cannot write {path}")


def add_output_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Flags of a run on the real runtime: which planner decides, which images, where results go."""
    from planner.base import PLANNERS

    g = parser.add_argument_group("run")
    g.add_argument("--planner", metavar="NAME",
                   help=f"who decides positions and layer placement each slot: {', '.join(PLANNERS)} "
                        "(default: ppo where a bundled policy fits the scenario, else greedy)")
    g.add_argument("--policy", metavar="RUN_DIR|FILE.npz",
                   help="trained policy for --planner ppo/a2c (default: the bundled one for the scenario)")
    g.add_argument("--images", metavar="DIR", help="capture these pictures (PNG/JPEG/BMP) instead of the built-in set")
    g.add_argument("--clock", choices=("real", "virtual"),
                   help="real: waits are slept; virtual: modeled waits are added up (the paper preset's default)")
    g.add_argument("--out", metavar="FILE", help="write config, every request's record and the summary as JSON")
