"""``splitinfer scenario``: the scenario ``launch`` would run with the same flags, and what it implies.

Resolution: the net's row of :mod:`splitinfer.core.defaults`, then preset, ``--config``, the flags,
``--set`` (later wins). ``--json`` prints the settings with a ``derived`` block (per-UAV devices,
hot cells, link rates, capacity, the planner ``launch`` picks when given none); ``launch --out``
writes the same two blocks in its ``config``.
"""
from __future__ import annotations

import argparse
import json

from splitinfer.cli.options import add_scenario_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_options(parser)
    parser.add_argument("--json", action="store_true", help="print the resolved settings and derived values as JSON")


def derived(s) -> dict:
    """What a scenario adds up to: the values ``launch`` works out from its settings."""
    from planner.planners.registry import LEARNED, default_planner
    from planner.policy.files import file_history
    from planner.policy.serving import find_bundled
    from splitinfer.core.channel import link_rate_bps
    from splitinfer.core.costs import net_profile
    from splitinfer.core.workload import make_workload

    profile = net_profile(s.net)
    grid, channel = s.grid.grid(), s.channel.channel()
    kinds = s.device_kinds()
    capacity = sum(k.mults_per_s for k in kinds) * s.slot_s / profile.total_mults
    planner = default_planner(s)
    served = find_bundled(LEARNED[planner], s) if planner in LEARNED else None
    return {
        "layers": profile.n_layers, "total_mults": profile.total_mults,
        "weight_bytes": profile.total_weight_bytes,
        "uav_devices": [k.name for k in kinds],
        "hot_cells": list(make_workload(s, 1).hot_cells),
        "link_rate_adjacent_bps": link_rate_bps(channel, grid, 0, 1) if grid.n_cells > 1 else None,
        "link_rate_across_bps": link_rate_bps(channel, grid, 0, grid.n_cells - 1) if grid.n_cells > 1 else None,
        "capacity_requests_per_slot": capacity,
        "requests_per_slot": s.requests / s.slots,
        "run_s": s.slots * s.slot_s,
        "planner": planner,
        "policy": None if served is None else file_history(served),  # the learned planner's file, what trained it
    }


def run(args: argparse.Namespace) -> int:
    from splitinfer.cli.options import scenario_from_args
    from splitinfer.core.weights import validate_weights
    from splitinfer.core.report import human_bytes, print_table

    from planner.policy.files import served_line

    s = scenario_from_args(args)
    if s.weights:
        validate_weights(s.net, s.weights)
    d = derived(s)
    if args.json:
        print(json.dumps({**s.to_json(), "derived": d}, indent=2))
        return 0

    def rate(bps):
        return "-" if bps is None else f"{bps / 1e6:.3f} Mbit/s"

    hot = f"{d['hot_cells']}" + ("" if s.hot_cells else f" (from seed {s.seed})")
    rows = [
        ["net", f"{s.net} ({d['layers']} layers, {d['total_mults']:,} mults, "
                f"{human_bytes(d['weight_bytes'])} weights)"],
        ["swarm", f"{s.uavs} UAVs: {', '.join(d['uav_devices'])}"],
        ["grid", f"{s.grid.rows}x{s.grid.cols} cells of {s.grid.cell_m:g} m; hot cells {hot}"],
        ["channel", f"B={s.channel.bandwidth_hz:g} Hz, P={s.channel.tx_power_w:g} W, "
                    f"sigma2={s.channel.noise_w:g} W, h0={s.channel.h0:g}, "
                    f"interference activity {s.channel.interference_activity:g}"],
        ["link rate", f"{rate(d['link_rate_adjacent_bps'])} adjacent, {rate(d['link_rate_across_bps'])} across the grid"],
        ["workload", f"{s.requests} requests over {s.slots} slots of {s.slot_s:g} s "
                     f"({d['requests_per_slot']:.1f} a slot; swarm compute fits "
                     f"{d['capacity_requests_per_slot']:.1f} a slot)"],
        ["clock", s.clock + (" (modeled waits, not slept)" if s.clock == "virtual" else "")],
        ["memory", f"{s.memory_mode}; mobility {s.mobility_cells or 'unlimited'} cells per slot"],
        ["planner", f"{d['planner']} (what launch uses when given no --planner)"],
        *([["policy", served_line(d["planner"], d["policy"])]] if d["policy"] else []),
        ["seed", str(s.seed)],
    ]
    print_table(f"scenario (preset {s.preset})", ["setting", "value"], rows)
    return 0
