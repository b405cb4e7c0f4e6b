"""``splitinfer profile``: the per-layer cost table of a net."""
from __future__ import annotations

import argparse
import json

from splitinfer.cli.options import add_output_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from splitinfer.core.defaults import NET_DEFAULTS

    parser.add_argument("--net", required=True, choices=list(NET_DEFAULTS), help="CNN to profile")
    add_output_options(parser)


def run(args: argparse.Namespace) -> int:
    from splitinfer.core.costs import net_profile
    from splitinfer.core.report import human_bytes, print_table

    profile = net_profile(args.net)
    if args.json:
        print(json.dumps(profile.to_json()))
        return 0
    rows = [[str(l.index), l.name, f"{l.mults:,}", f"{l.weight_bytes:,}", f"{l.out_bytes:,}",
             "x".join(map(str, l.out_shape))] for l in profile.layers]
    rows.append(["", "total", f"{profile.total_mults:,}", f"{profile.total_weight_bytes:,}",
                 f"input {profile.input_bytes:,}", "x".join(map(str, profile.input_shape))])
    print_table(f"{args.net}: {profile.n_layers} paper layers, weights {human_bytes(profile.total_weight_bytes)}",
                ["j", "layer", "c_j mults", "m_j weight bytes", "K_j out bytes", "out shape"], rows)
    return 0
