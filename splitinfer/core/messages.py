"""Control messages and events: JSON objects with a ``type`` and the protocol version ``v``,
and the schema every received one is checked against before it is read.

A message may carry a binary payload (an image, logits) described by its JSON part.
"""
from __future__ import annotations

import json
from typing import Any, Callable

from splitinfer.core.wire import MAX_HOPS, MAX_LAYERS, WIRE_VERSION, WireError, is_int, is_num


def encode_msg(kind: str, **fields: Any) -> bytes:
    return json.dumps({"v": WIRE_VERSION, "type": kind, **fields}, separators=(",", ":")).encode()


def decode_msg(raw: bytes) -> dict:
    try:
        d = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise WireError(f"message is not JSON: {exc}") from None
    if not isinstance(d, dict) or not isinstance(d.get("type"), str):
        raise WireError("message has no type")
    if d.get("v") != WIRE_VERSION:
        raise WireError(f"message version {d.get('v')!r}, this build speaks {WIRE_VERSION}")
    return d


# --- message schemas ---------------------------------------------------------------------------

def _int(lo: int = 0, hi: int = 1 << 62):
    return lambda v: is_int(v) and lo <= v <= hi


def _str(n: int = 4096):
    return lambda v: isinstance(v, str) and len(v) <= n


def _opt(check):
    return lambda v: v is None or check(v)


def _list(check, n: int = 4096):
    return lambda v: isinstance(v, list) and len(v) <= n and all(check(x) for x in v)


def _obj(v) -> bool:
    return isinstance(v, dict)


def _bool(v) -> bool:
    return isinstance(v, bool)


_ID, _NUM, _REQ = _int(0, 1 << 20), is_num, _int()
_ROUTE = _list(_ID, MAX_LAYERS)
_SHAPE = _list(_int(1, 1 << 31), 8)

#: type -> {field: check}; every listed field is required, others are ignored. Semantic checks
#: (is that UAV in the roster, is that request pending) are the receiver's.
SCHEMAS: dict[str, dict[str, Callable[[Any], bool]]] = {
    # coordinator -> worker
    "keys": {"uav": _ID, "pairs": _obj},  # the UAV's pair keys (hex), sealed and encrypted under its own key
    "configure": {"run": _str(16), "net": _str(64), "seed": _int(), "weights": _obj, "clock": _str(16),
                  "specs": _list(_obj, MAX_LAYERS), "mults": _obj, "weight_bytes": _obj, "in_shapes": _obj,
                  "channel": _obj, "grid": _obj, "roster": _obj, "memory_mode": _str(16)},
    "slot": {"slot": _int(), "positions": _obj, "hold": _list(_int(1, MAX_LAYERS), MAX_LAYERS),
             "uses": _list(_int(1, MAX_LAYERS), 1 << 20), "roster": _obj},  # uses: one entry per request's layer
    "capture": {"run": _str(16), "request": _REQ, "route": _ROUTE, "dtype": _str(16), "shape": _SHAPE,
                "capture_t": _opt(_NUM)},
    "reroute": {"request": _REQ, "route": _ROUTE},
    "locate": {"requests": _list(_REQ, 1 << 16)},
    "stop": {},
    "ping": {"n": _int()},  # the start-up overhead probe (--time-dilation auto)
    "dilation": {"dilation": _NUM},
    "go": {"run": _str(16), "request": _REQ},  # virtual clock: release a parked stage
    # worker -> worker
    "ack": {"request": _REQ, "layer": _int(0, MAX_LAYERS), "uav": _ID},
    "warm": {"uav": _ID},  # its payload (devices.zconf.WARM_BYTES) makes Zenoh map the sender's shared memory now
    # worker -> coordinator
    "hello": {"uav": _ID, "device": _str(64), "pid": _int(), "memory_bytes": _int(), "mults_per_s": _NUM},
    "configured": {"uav": _ID, "ok": _bool},
    "slot_ready": {"slot": _int(), "uav": _ID, "hold": _list(_int(1, MAX_LAYERS), MAX_LAYERS), "ok": _bool},
    "located": {"uav": _ID, "has": _obj},
    "result": {"request": _REQ, "uav": _ID, "capture_t": _NUM, "decision_t": _NUM, "decided": _int(0, 1 << 20),
               "dtype": _str(16), "shape": _SHAPE, "hops": _list(_obj, MAX_HOPS)},
    "failed": {"request": _REQ, "uav": _ID, "reason": _str()},
    "bye": {"uav": _ID},
    "error": {"uav": _ID, "reason": _str()},
    "pong": {"uav": _ID, "n": _int()},
    "ready": {"run": _str(16), "request": _REQ, "uav": _ID, "ready_t": _NUM},  # virtual clock: a stage is ready
}


def check_msg(msg: dict, allowed: tuple[str, ...] | None = None) -> dict:
    """``msg`` if its type is known (and ``allowed``) and its fields have the listed types."""
    kind = msg.get("type")
    schema = SCHEMAS.get(kind)
    if schema is None or (allowed is not None and kind not in allowed):
        raise WireError(f"unexpected message type {kind!r}")
    for name, ok in schema.items():
        if name not in msg:
            raise WireError(f"{kind} message without {name!r}")
        if not ok(msg[name]):
            raise WireError(f"{kind} message: bad {name!r} ({str(msg[name])[:40]})")
    return msg
