"""``splitinfer scenario``: the resolved scenario (preset, then --config, then flags, then --set)."""
from __future__ import annotations

import argparse
import json

from splitinfer.cli.options import add_scenario_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_options(parser)
    parser.add_argument("--json", action="store_true", help="print the resolved settings as JSON")


def run(args: argparse.Namespace) -> int:
    from splitinfer.channel import link_rate_bps
    from splitinfer.cli.options import scenario_from_args
    from splitinfer.costs import net_profile
    from splitinfer.nets import validate_weights
    from splitinfer.report import human_bytes, print_table

    s = scenario_from_args(args)
    if s.weights:
        validate_weights(s.net, s.weights)
    if args.json:
        print(json.dumps(s.to_json(), indent=2))
        return 0
    profile = net_profile(s.net)
    grid, channel = s.grid.grid(), s.channel.channel()
    near = link_rate_bps(channel, grid, 0, 1)
    far = link_rate_bps(channel, grid, 0, grid.n_cells - 1)
    capacity = sum(k.mults_per_s for k in s.device_kinds()) * s.slot_s / profile.total_mults
    rows = [
        ["net", f"{s.net} ({profile.n_layers} layers, {profile.total_mults:,} mults, "
                f"{human_bytes(profile.total_weight_bytes)} weights)"],
        ["swarm", f"{s.uavs} UAVs: {', '.join(k.name for k in s.device_kinds())}"],
        ["grid", f"{s.grid.rows}x{s.grid.cols} cells of {s.grid.cell_m:g} m; "
                 f"hot cells {list(s.hot_cells) or f'{s.n_hot_cells} from seed {s.seed}'}"],
        ["channel", f"B={s.channel.bandwidth_hz:g} Hz, P={s.channel.tx_power_w:g} W, "
                    f"sigma2={s.channel.noise_w:g} W, h0={s.channel.h0:g}, "
                    f"interference activity {s.channel.interference_activity:g}"],
        ["link rate", f"{near / 1e6:.3f} Mbit/s adjacent, {far / 1e6:.3f} Mbit/s across the grid"],
        ["workload", f"{s.requests} requests over {s.slots} slots of {s.slot_s:g} s "
                     f"(swarm compute fits {capacity:.1f} requests per slot)"],
        ["clock", s.clock + (" (modeled waits, not slept)" if s.clock == "virtual" else "")],
        ["memory", f"{s.memory_mode}; mobility {s.mobility_cells or 'unlimited'} cells per slot"],
    ]
    print_table(f"scenario (preset {s.preset})", ["setting", "value"], rows)
    return 0
