"""What travels between the coordinator and the UAV workers: key expressions, frames, messages.

Pure data, no Zenoh import, so both sides (and tests) share one definition.

Keys (``P`` = ``splitinfer/<swarm>``):

- ``P/alive/<uav>``: a worker's liveliness token; ``P/coord``: the coordinator's.
- ``P/ctl/<uav>``: control messages to one worker (configure, slot, capture, stop) and the
  acknowledgements other workers send it for frames they received.
- ``P/data/<uav>``: activation chunks for one worker (paced by the sender's radio).
- ``P/up``: events from workers to the coordinator (hello, configured, slot_ready, result, failed, bye).

A *frame* is one activation (or the captured image) on its way to the next UAV. It is sent as
one or more chunks; every chunk's attachment is the frame header (:class:`FrameHeader`) plus the
chunk's offset, so the receiver can reassemble and check it. Control messages and events are
JSON objects with a ``type`` and the protocol version ``v``; a message may carry a binary
payload (an image, logits) described by its JSON part.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

#: Bumped on any incompatible change; a frame or message with another version is rejected.
WIRE_VERSION = 1
_DTYPES = {"float32": np.float32, "float64": np.float64, "float16": np.float16, "int64": np.int64}


class WireError(ValueError):
    """A frame or message that is malformed, of another protocol version, or inconsistent."""


def prefix(swarm: str) -> str:
    return f"splitinfer/{swarm}"


def key_alive(swarm: str, uav: int | str = "*") -> str:
    return f"{prefix(swarm)}/alive/{uav}"


def key_coord(swarm: str) -> str:
    return f"{prefix(swarm)}/coord"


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


# --- tensors -----------------------------------------------------------------------------------

def tensor_bytes(tensor) -> tuple[str, tuple[int, ...], bytes]:
    """(dtype, shape, raw bytes) of a CPU tensor, C order: what a frame carries."""
    arr = tensor.detach().contiguous().numpy()
    return str(arr.dtype), tuple(arr.shape), arr.tobytes()


def bytes_tensor(dtype: str, shape: tuple[int, ...], data: bytes | bytearray | memoryview):
    """The tensor back from a frame's bytes (a writable copy, so torch does not warn)."""
    import torch

    if dtype not in _DTYPES:
        raise WireError(f"unsupported dtype {dtype!r}")
    expected = int(np.prod(shape, dtype=np.int64)) * np.dtype(_DTYPES[dtype]).itemsize
    if len(data) != expected:
        raise WireError(f"{len(data)} bytes do not make a {dtype} tensor of shape {tuple(shape)}")
    arr = np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(shape)
    return torch.from_numpy(arr.copy())


# --- frames ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameHeader:
    """One activation in flight: which request, which layer produced it, how to read its bytes.

    ``layer`` is the paper layer whose output this is (0: the captured image, K_0); the
    receiver computes from ``layer + 1``. ``route`` is the UAV for every layer, so each worker
    knows where to send next. Times are on the run's clock (wall seconds, or modeled seconds
    under the virtual clock): ``capture_t`` when the source UAV took the image, ``ready_t`` when
    the sender's radio finished the transfer. ``hops`` accumulates what each UAV did so far
    (compute segments and transfers), so the decision arrives with the request's whole story.
    ``auth`` is reserved for a message authentication code (not checked yet).
    """

    run: str
    request: int
    source: int
    route: tuple[int, ...]
    layer: int
    dtype: str
    shape: tuple[int, ...]
    length: int
    sender: int
    dest: int
    capture_t: float
    ready_t: float = 0.0
    offset: int = 0  # this chunk's first byte within the frame
    sent_bytes: int = 0  # bytes the sender counted, filled in on the last chunk
    hops: tuple = ()
    v: int = WIRE_VERSION
    auth: str | None = None

    def to_bytes(self) -> bytes:
        d = asdict(self)
        return json.dumps(d, separators=(",", ":")).encode()

    @classmethod
    def from_bytes(cls, raw: bytes) -> "FrameHeader":
        try:
            d = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise WireError(f"frame header is not JSON: {exc}") from None
        if not isinstance(d, dict):
            raise WireError("frame header is not an object")
        if d.get("v") != WIRE_VERSION:
            raise WireError(f"frame version {d.get('v')!r}, this build speaks {WIRE_VERSION}")
        try:
            h = cls(**{**d, "route": tuple(d["route"]), "shape": tuple(d["shape"]),
                       "hops": tuple(d.get("hops", ()))})
        except (KeyError, TypeError) as exc:
            raise WireError(f"frame header fields: {exc}") from None
        h.check()
        return h

    def check(self) -> None:
        if not isinstance(self.run, str) or not isinstance(self.request, int):
            raise WireError("frame header: run must be text and request an integer")
        if not self.route or any(not isinstance(u, int) for u in self.route):
            raise WireError("frame header: route must be a non-empty list of UAV ids")
        if not 0 <= self.layer < len(self.route):
            raise WireError(f"frame header: layer {self.layer} outside route of {len(self.route)} layers")
        if self.dtype not in _DTYPES:
            raise WireError(f"frame header: unsupported dtype {self.dtype!r}")
        expected = int(np.prod(self.shape, dtype=np.int64)) * np.dtype(_DTYPES[self.dtype]).itemsize
        if self.length != expected or self.length <= 0:
            raise WireError(f"frame header: length {self.length} does not match {self.dtype}{list(self.shape)}")
        if not 0 <= self.offset < self.length:
            raise WireError(f"frame header: chunk offset {self.offset} outside frame of {self.length} bytes")

    def chunk(self, offset: int, **changes: Any) -> "FrameHeader":
        return replace(self, offset=offset, **changes)


@dataclass
class Reassembly:
    """Chunks of one frame coming together; complete when every byte has arrived, in order."""

    header: FrameHeader
    buffer: bytearray = field(init=False)
    received: int = 0

    def __post_init__(self) -> None:
        self.buffer = bytearray(self.header.length)

    def add(self, header: FrameHeader, payload: bytes) -> bool:
        if header.offset != self.received:
            raise WireError(f"request {header.request} layer {header.layer}: chunk at {header.offset}, "
                            f"expected {self.received}")
        end = header.offset + len(payload)
        if end > self.header.length:
            raise WireError(f"request {header.request}: chunk overruns frame of {self.header.length} bytes")
        self.buffer[header.offset:end] = payload
        self.received = end
        if end == self.header.length:
            self.header = header  # the last chunk carries the sender's count and ready time
            return True
        return False


def chunk_bounds(length: int, chunk: int) -> list[tuple[int, int]]:
    """[(start, end), ...] covering ``length`` bytes in pieces of at most ``chunk``."""
    if chunk <= 0:
        raise ValueError("chunk size must be positive")
    return [(a, min(a + chunk, length)) for a in range(0, length, chunk)] or [(0, 0)]


# --- control messages and events --------------------------------------------------------------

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
