"""Zenoh configuration for the swarm: peers, multicast scouting off, a hub endpoint, gossip.

Every session (coordinator and workers) is a peer. The coordinator listens on the hub endpoint;
each worker connects to the hub and listens itself (peers do not relay, so a worker that does
not listen cannot be reached by the others); gossip then builds the full mesh. No router and
no config file are needed. ``ZENOH_CONFIG`` style overrides are not read on purpose: the runtime
depends on these settings (see DESIGN.md §4).
"""
from __future__ import annotations

import json
import socket
from typing import Sequence


def peer_config(listen: Sequence[str] = (), connect: Sequence[str] = (), shared_memory: bool = True):
    """``shared_memory=False`` keeps every payload on the TCP link; otherwise Zenoh moves payloads
    of 3 kB and more between processes of one host through /dev/shm, whatever the endpoint."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not shared_memory:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free now (the hub binds it right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def check_endpoint(text: str) -> str:
    """``tcp/HOST:PORT`` (or udp/quic/...); a one-line error for anything else."""
    from splitinfer.errors import UserError

    proto, sep, rest = text.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or not proto or not colon or not host or not port.isdigit():
        raise UserError(f"endpoint must look like tcp/HOST:PORT, got {text!r}")
    return text
