"""The key expressions of a swarm, and the ids read back from them.

Keys (``P`` = ``splitinfer/<swarm>``):

- ``P/alive/<uav>``: a worker's liveliness token; ``P/coord/<run>``: the coordinator's, which
  names the run every sealed sample must carry.
- ``P/ctl/<uav>``: control messages to one worker (configure, slot, capture, stop) and the
  acknowledgements other workers send it for frames they received.
- ``P/data/<uav>``: activation chunks for one worker (paced by the sender's radio).
- ``P/up``: events from workers to the coordinator (hello, configured, slot_ready, result, failed, bye).
"""
from __future__ import annotations

from splitinfer.core.wire import WireError


def prefix(swarm: str) -> str:
    return f"splitinfer/{swarm}"


def key_alive(swarm: str, uav: int | str = "*") -> str:
    return f"{prefix(swarm)}/alive/{uav}"


def key_coord(swarm: str, run: str = "*") -> str:
    return f"{prefix(swarm)}/coord/{run}"


def run_from_key(key: str) -> str:
    tail = str(key).rsplit("/", 1)[-1]
    if not tail or len(tail) > 16 or not all(c in "0123456789abcdef" for c in tail):
        raise WireError(f"no run id at the end of key {key!r}")
    return tail


def key_ctl(swarm: str, uav: int) -> str:
    return f"{prefix(swarm)}/ctl/{uav}"


def key_data(swarm: str, uav: int) -> str:
    return f"{prefix(swarm)}/data/{uav}"


def key_up(swarm: str) -> str:
    return f"{prefix(swarm)}/up"


def uav_from_key(key: str) -> int:
    tail = str(key).rsplit("/", 1)[-1]
    if not tail.isdigit():
        raise WireError(f"no UAV id at the end of key {key!r}")
    return int(tail)
