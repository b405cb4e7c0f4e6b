"""Option bundles shared by subcommands, and their one conversion into a :class:`Scenario`."""
from __future__ import annotations

import argparse
import math
from typing import Any

from splitinfer.core.defaults import DEFAULT_NET, NET_DEFAULTS, REQUESTS_PER_SLOT, describe_defaults
from splitinfer.core.errors import UserError


def add_scenario_options(parser: argparse.ArgumentParser) -> None:
    """Flags for what users vary in a scenario; ``--config``/``--set`` reach every other setting.

    Defaults: :mod:`splitinfer.core.defaults` (per net) under the library's :class:`Scenario`."""
    from dataclasses import fields

    from splitinfer.core.config import DEFAULT_DEVICE_MIX, DEVICE_KINDS, PRESETS, ChannelConfig, GridConfig, Scenario

    s = argparse.Namespace(**{f.name: f.default for f in fields(Scenario)})  # no instance: validating loads torch
    grid = GridConfig()
    g = parser.add_argument_group("scenario (defaults per net: " + describe_defaults() + ")")
    g.add_argument("--net", choices=list(NET_DEFAULTS), help=f"CNN to split (default: {DEFAULT_NET})")
    g.add_argument("--uavs", type=int, help=f"number of UAVs in the swarm (default: {s.uavs})")
    g.add_argument("--grid", metavar="ROWSxCOLS", help=f"grid of cells (default: {grid.rows}x{grid.cols})")
    g.add_argument("--cell-m", type=float, help=f"cell side in metres (default: {grid.cell_m:g})")
    g.add_argument("--hot-cells", metavar="N|C1,C2,..",
                   help="number of hot cells (placed from the seed) or a list of cell indices "
                        f"(default: {s.n_hot_cells})")
    g.add_argument("--devices", metavar="KIND,..",
                   help=f"device kinds cycled over the UAVs, of {', '.join(DEVICE_KINDS)} "
                        f"(default: {','.join(DEFAULT_DEVICE_MIX)})")
    g.add_argument("--requests", type=int, help="total requests over the run (default: 4 a slot)")
    g.add_argument("--rate", type=float, metavar="PER_UAV_PER_S",
                   help="Poisson request rate per UAV per second, instead of --requests")
    g.add_argument("--slots", type=int, help="number of time slots (default: the net's, above)")
    g.add_argument("--slot-s", type=float,
                   help="slot length in seconds; compute cap per slot is e_i * slot (default: the net's, above)")
    g.add_argument("--preset", choices=list(PRESETS), default="default",
                   help="default: 20 MHz, real clock; paper: Table 2 as written (1 kHz), virtual clock")
    g.add_argument("--clock", choices=("real", "virtual"),
                   help="real: waits are slept; virtual: modeled waits are added up "
                        "(default: the preset's, real for default, virtual for paper)")
    g.add_argument("--interference", type=float, metavar="ACTIVITY",
                   help="add an SINR term: each other UAV transmits this fraction of the time "
                        f"(default: {ChannelConfig().interference_activity:g}, plain SNR)")
    g.add_argument("--mobility", type=int, metavar="CELLS",
                   help=f"most cells a UAV moves per slot, 0 = any (default: {s.mobility_cells})")
    g.add_argument("--weights", metavar="FILE",
                   help="state dict in torchvision's format (default: LeNet's bundled weights, "
                        "seeded ones for AlexNet and VGG16)")
    g.add_argument("--seed", type=int, help=f"seed for weights, workload and planners (default: {s.seed})")
    g.add_argument("--config", metavar="FILE.toml", help="scenario settings from a TOML file")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any setting, e.g. --set channel.bandwidth_hz=5e6 (repeatable)")


def _kind_files(o: dict[str, Any]) -> dict[str, Any]:
    """``--devices laptop.toml,rpi-560``: the files' device kinds, and their names in the mix."""
    from splitinfer.core.config.kinds import PREFIX, read_kinds

    names, extra = [], {}
    for item in (i.strip() for i in o["devices"].split(",")):
        if item.endswith(".toml"):
            for kind in read_kinds(item).values():
                names.append(kind.name)
                extra[f"{PREFIX}{kind.name}.mults_per_s"] = kind.mults_per_s
                extra[f"{PREFIX}{kind.name}.memory_bytes"] = kind.memory_bytes
        elif item:
            names.append(item)
    return {**extra, "devices": ",".join(names)}


def _grid_overrides(text: str) -> dict[str, Any]:
    rows, sep, cols = text.lower().partition("x")
    if not sep or not rows.isdigit() or not cols.isdigit():
        raise UserError(f"--grid takes ROWSxCOLS, e.g. 5x5, got {text!r}")
    return {"grid.rows": int(rows), "grid.cols": int(cols)}


def scenario_from_args(args: argparse.Namespace):
    """The net's defaults, then preset, then --config, then the flags, then --set: later wins."""
    from splitinfer.core.config import parse_set_args, resolve_scenario

    o: dict[str, Any] = {}
    simple = {"net": "net", "uavs": "uavs", "cell_m": "grid.cell_m", "requests": "requests",
              "slots": "slots", "slot_s": "slot_s", "interference": "channel.interference_activity",
              "mobility": "mobility_cells", "weights": "weights", "seed": "seed", "devices": "devices",
              "clock": "clock"}
    for attr, key in simple.items():
        if getattr(args, attr, None) is not None:
            o[key] = getattr(args, attr)
    if isinstance(o.get("devices"), str):
        o.update(_kind_files(o))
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
    scenario = resolve_scenario(getattr(args, "preset", "default") or "default", getattr(args, "config", None), o)
    rate = getattr(args, "rate", None)
    if rate is not None:
        scenario = _with_poisson_count(scenario, rate)
    return scenario


def _with_poisson_count(s, rate: float):
    import dataclasses

    import numpy as np

    mean = rate * s.uavs * s.slots * s.slot_s
    if not (rate >= 0 and math.isfinite(mean) and mean < 1e7):
        raise UserError(f"--rate must be >= 0 and give fewer than 10 million requests, got {rate}")
    count = int(np.random.default_rng([s.seed, 7]).poisson(mean))
    return dataclasses.replace(s, requests=count)


def writable_path(path: str | None, flag: str = "--out", make_parents: bool = False) -> None:
    """Fail before the work, not after it, when results could not be written: the file is opened
    for appending (and removed again if that made it), since permission bits do not tell root
    where it cannot write (``/proc``, a read-only mount).

    With ``make_parents`` a missing folder under the working directory (``runs/x.json``) is made."""
    import os

    if path is None:
        return
    folder = os.path.dirname(os.path.abspath(path))
    inside = os.path.abspath(folder).startswith(os.getcwd() + os.sep)
    if make_parents and inside and not os.path.exists(folder):
        os.makedirs(folder, exist_ok=True)
    if not os.path.isdir(folder) or os.path.isdir(path):
        raise UserError(f"{flag}: cannot write {path}")
    existed = os.path.exists(path)
    try:
        with open(path, "a"):
            pass
    except OSError as exc:
        raise UserError(f"{flag}: cannot write {path}: {exc.strerror}") from None
    if not existed:
        os.remove(path)


def make_folder(path, flag: str = "--out") -> None:
    """Make a run folder (and its parents) before the work, or a one-line error saying why not."""
    from pathlib import Path

    try:
        Path(path).mkdir(parents=True)
    except OSError as exc:
        raise UserError(f"{flag}: cannot create {path}: {exc.strerror}") from None


def add_output_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


class Renamed(argparse.Action):
    """An option's old spelling: it sets the new option and says so in one line on stderr.

    One word means one thing in every command: ``--out DIR`` the folder results go into (bench,
    train), ``--record FILE.json`` one run's record (launch, plan), ``--json`` JSON on stdout,
    ``--loadgen-scenario`` LoadGen's scenario where ``--config`` and ``splitinfer scenario`` are
    the swarm's."""

    def __init__(self, option_strings, dest, new: str = "", why: str = "", **kwargs) -> None:
        self.new, self.why = new, why
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        import sys

        print(f"{parser.prog}: {option_string} is now {self.new}{self.why}; the old spelling works for now",
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_renamed(parser, old: str, new: str, dest: str, why: str = "", **kwargs) -> None:
    """``old`` kept working as ``new`` (same ``dest``), hidden from the help, with a notice when used."""
    parser.add_argument(old, dest=dest, action=Renamed, new=new, why=why, help=argparse.SUPPRESS,
                        default=argparse.SUPPRESS, **kwargs)


#: why launch's and plan's --out became --record, as the notice says it
OUT_IS_A_FOLDER = " (--out names a folder, as in bench and train)"


def add_record_option(parser, what: str) -> None:
    """``--record FILE.json`` (``what`` it holds), and its old spelling ``--out``."""
    parser.add_argument("--record", metavar="FILE.json", help=f"write {what} as JSON")
    add_renamed(parser, "--out", "--record", "record", OUT_IS_A_FOLDER, metavar="FILE.json")


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Flags of a run on the real runtime: which planner decides, which images, where results go."""
    from planner.planners.registry import PLANNERS

    g = parser.add_argument_group("run")
    g.add_argument("--planner", metavar="NAME",
                   help=f"who decides positions and layer placement each slot: {', '.join(PLANNERS)}, a name an "
                        "installed package adds, or a class of your own: package.module:Class or path/to/file.py:Class "
                        "(default: ppo where a bundled policy fits the scenario, else greedy)")
    g.add_argument("--policy", metavar="RUN_DIR|FILE.npz|MODEL.zip",
                   help="trained policy for --planner ppo/a2c: a 'splitinfer train' run folder, its policy.npz, or a "
                        "stable-baselines3 model.zip trained on splitinfer/Layer-v0 (default: the bundled one)")
    g.add_argument("--images", metavar="DIR", help="capture these pictures (PNG/JPEG/BMP) instead of the built-in set")
    add_record_option(g, "config, every request's record and the summary")
    g.add_argument("--time-dilation", default="auto", metavar="auto|F",
                   help="run every modeled duration F times slower and divide measured ones by F (default "
                        "auto: the smallest F keeping the host's per-hop overhead under 2%% of the shortest stage)")
    g.add_argument("--backend", choices=("emulated", "native"), default="emulated",
                   help="emulated: compute throttled to e_i, radio paced at rho; native: neither, "
                        "the host's own speed (the runtime's cost on one host, the real latency on boards)")


def time_dilation_arg(text: str) -> float | str:
    """``auto`` or a factor >= 1; a one-line error otherwise."""
    if text == "auto":
        return text
    try:
        f = float(text)
    except ValueError:
        f = float("nan")
    if not (1 <= f < 1e6):
        raise UserError(f"--time-dilation takes auto or a factor >= 1, got {text!r}")
    return f


def add_hosts_options(parser: argparse.ArgumentParser) -> None:
    """Where the workers run and what shapes their links (see splitinfer.runtime.hosts)."""
    from splitinfer.runtime.hosts import HOSTS, RADIOS

    g = parser.add_argument_group("hosts and radio")
    g.add_argument("--hosts", choices=HOSTS, default="local",
                   help="local: workers on loopback; netns: one network namespace per UAV on links the run "
                        "creates, Zenoh over TCP without shared memory (needs root)")
    g.add_argument("--radio", choices=RADIOS, default="app",
                   help="app: each worker paces its chunks at rho; tc: the kernel shapes every UAV-to-UAV link "
                        "at rho, changed each slot (needs --hosts netns)")
    g.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="drop this fraction of packets (kernel, at random) on every UAV-to-UAV link (needs --hosts netns)")
    g.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                   help="netem: delay every packet on UAV-to-UAV links by 0..MS ms (needs --hosts netns and a kernel "
                        "with netem)")


def hosts_from_args(args: argparse.Namespace, clock: str = "real"):
    """The run's hosts and radio, checked; ``--hosts netns`` without root is refused here, before
    anything starts."""
    from splitinfer.runtime.hosts import HostsConfig

    conf = HostsConfig(args.hosts, args.radio, args.loss, args.jitter).check(clock)
    if conf.hosts == "netns":
        from splitinfer.runtime.netns import check_allowed

        check_allowed()
    return conf
