"""What carries an activation between UAVs: the frame header, its hop records, reassembly.

Pure data, no Zenoh import, so both sides (and tests) share one definition. The key expressions
are :mod:`splitinfer.core.keys`; control messages and their schemas :mod:`splitinfer.core.messages`.

A *frame* is one activation (or the captured image) on its way to the next UAV. It is sent as
one or more chunks; every chunk's attachment is the frame header (:class:`FrameHeader`) plus the
chunk's offset, so the receiver can reassemble and check it.
"""
from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable

import numpy as np
import orjson

#: Bumped on any incompatible change; a frame or message with another version is rejected.
WIRE_VERSION = 1
_DTYPES = {"float32": np.float32, "float64": np.float64, "float16": np.float16, "int64": np.int64}
_ITEMSIZE = {name: np.dtype(t).itemsize for name, t in _DTYPES.items()}


class WireError(ValueError):
    """A frame or message that is malformed, of another protocol version, or inconsistent."""


# --- tensors -----------------------------------------------------------------------------------

def tensor_bytes(tensor) -> tuple[str, tuple[int, ...], bytes]:
    """(dtype, shape, raw bytes) of a CPU tensor, C order: what a frame carries."""
    # tobytes() writes C order whatever the strides: no contiguous() call (one torch call fewer a hop)
    arr = (tensor.detach() if tensor.requires_grad else tensor).numpy()
    return str(arr.dtype), arr.shape, arr.tobytes()


def bytes_tensor(dtype: str, shape: tuple[int, ...], data: bytes | bytearray | memoryview):
    """The tensor back from a frame's bytes, over their own memory (no copy; the tensor keeps them
    alive).

    Over ``bytes`` the tensor is read-only memory torch does not know to be read-only: nothing may
    write into it. Nothing does: a layer's input is never written in place (the first module of
    every paper layer is a conv, linear, pool, flatten or dropout, checked by tests/test_nets.py),
    and a received frame's bytes belong to its job alone."""
    import torch

    if dtype not in _DTYPES:
        raise WireError(f"unsupported dtype {dtype!r}")
    expected = math.prod(shape) * _ITEMSIZE[dtype]
    if len(data) != expected:
        raise WireError(f"{len(data)} bytes do not make a {dtype} tensor of shape {tuple(shape)}")
    _spend_read_only_warning()
    return torch.from_numpy(np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(shape))


@functools.cache  # once a process
def _spend_read_only_warning() -> None:
    """torch warns, once a process, that a tensor over read-only memory could be written (see
    :func:`bytes_tensor`): that once is spent here, unseen."""
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.from_numpy(np.frombuffer(bytes(4), dtype=np.float32))


# --- frames ------------------------------------------------------------------------------------

#: No net here has more paper layers than this; a longer route is not ours.
MAX_LAYERS = 64
#: most hop records a request carries (a transfer and a compute segment per layer, with room)
MAX_HOPS = 4 * MAX_LAYERS


def is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _tuple(v):
    if not isinstance(v, list):
        raise TypeError(f"expected a list, got {type(v).__name__}")
    return tuple(v)


#: most bytes of earlier hop records a frame may carry (MAX_HOPS records of ~250 bytes, with room)
MAX_EARLIER_HOPS_BYTES = 128 << 10


@dataclass(frozen=True)
class EarlierHops:
    """The hop records a frame carries before its newest one, as the JSON they came in (records
    separated by commas, no brackets): passed on from UAV to UAV unread, and read once, with the
    result (:func:`hop_records`). Late in a VGG16 route a header carries ~30 records: parsing and
    writing them again at every hop cost ~40 us of its ~80 (hot; several times that in a hop)."""

    raw: bytes


def _unread(hops) -> int:
    """1 if ``hops`` begins with :class:`EarlierHops` (records not read yet), else 0."""
    return 1 if hops and isinstance(hops[0], EarlierHops) else 0


def hop_records(hops) -> list[dict]:
    """Every record of a request's ``hops`` (an :class:`EarlierHops` first, then dicts), read and
    checked as the frame header once checked them all: objects, at most :data:`MAX_HOPS`."""
    hops = list(hops)
    if _unread(hops):
        try:
            earlier = orjson.loads(b"[" + hops[0].raw + b"]")
        except ValueError as exc:
            raise WireError(f"earlier hop records are not JSON: {exc}") from None
        if not all(isinstance(h, dict) for h in earlier):
            raise WireError("earlier hop records must be objects")
        hops[:1] = earlier
    if len(hops) > MAX_HOPS:
        raise WireError(f"{len(hops)} hop records, at most {MAX_HOPS} are carried")
    return hops


@dataclass(frozen=True)
class FrameHeader:
    """One activation in flight: which request, which layer produced it, how to read its bytes.

    ``layer`` is the paper layer whose output this is (0: the captured image, K_0); the
    receiver computes from ``layer + 1``. ``route`` is the UAV for every layer, so each worker
    knows where to send next. Times are on the run's clock (wall seconds, or modeled seconds
    under the virtual clock): ``capture_t`` when the source UAV took the image, ``ready_t`` when
    the sender's radio finished the transfer. ``hops`` accumulates what each UAV did so far
    (compute segments and transfers), so the decision arrives with the request's whole story;
    on the wire the records before the newest follow the header's JSON, after a newline, as
    :class:`EarlierHops`.
    Authentication is not the header's business: the whole attachment is sealed around it
    (:mod:`splitinfer.core.auth`).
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

    def to_bytes(self) -> bytes:
        """The header's JSON with its newest hop record, then (after a newline, which JSON from
        orjson never holds) the earlier records, those that came with the frame as they came."""
        hops = self.hops
        first = _unread(hops)
        earlier = hops[0].raw if first else b""
        added = hops[first:-1]
        if added:
            more = orjson.dumps(added)[1:-1]
            earlier = earlier + b"," + more if earlier else more
        # a dict, not dataclasses.asdict (it deep-copies every hop record); orjson, not json
        head = orjson.dumps({**{name: getattr(self, name) for name in _HEADER_FIELDS}, "hops": hops[-1:]})
        return head + b"\n" + earlier if earlier else head

    @classmethod
    def from_bytes(cls, raw: bytes) -> "FrameHeader":
        raw, _newline, earlier = raw.partition(b"\n")
        if len(earlier) > MAX_EARLIER_HOPS_BYTES:
            raise WireError(f"frame header: {len(earlier)} bytes of earlier hop records, at most "
                            f"{MAX_EARLIER_HOPS_BYTES} are carried")
        try:
            d = orjson.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise WireError(f"frame header is not JSON: {exc}") from None
        if not isinstance(d, dict):
            raise WireError("frame header is not an object")
        if d.get("v") != WIRE_VERSION:
            raise WireError(f"frame version {d.get('v')!r}, this build speaks {WIRE_VERSION}")
        try:
            hops = _tuple(d.get("hops", ()))
            h = cls(**{**d, "route": _tuple(d["route"]), "shape": _tuple(d["shape"]),
                       "hops": (EarlierHops(earlier), *hops) if earlier else hops})
        except (KeyError, TypeError) as exc:
            raise WireError(f"frame header fields: {exc}") from None
        h.check()
        return h

    def check(self) -> None:
        """Types and ranges of every field (a header comes from the wire: trust nothing)."""
        if not isinstance(self.run, str) or not is_int(self.request) or self.request < 0:
            raise WireError("frame header: run must be text and request an integer >= 0")
        if (not isinstance(self.route, tuple) or not 0 < len(self.route) <= MAX_LAYERS
                or any(not is_int(u) or u < 0 for u in self.route)):
            raise WireError("frame header: route must be a non-empty list of UAV ids")
        for name in ("source", "sender", "dest", "layer", "length", "offset", "sent_bytes"):
            if not is_int(getattr(self, name)) or getattr(self, name) < 0:
                raise WireError(f"frame header: {name} must be an integer >= 0")
        for name in ("capture_t", "ready_t"):
            if not is_num(getattr(self, name)):
                raise WireError(f"frame header: {name} must be a finite number")
        if not 0 <= self.layer < len(self.route):
            raise WireError(f"frame header: layer {self.layer} outside route of {len(self.route)} layers")
        if self.dtype not in _DTYPES:
            raise WireError(f"frame header: unsupported dtype {self.dtype!r}")
        if (not isinstance(self.shape, tuple) or not 0 < len(self.shape) <= 8
                or any(not is_int(d) or not 0 < d <= 1 << 31 for d in self.shape)):
            raise WireError(f"frame header: shape {self.shape!r} is not a list of positive sizes")
        hops = self.hops
        if not isinstance(hops, tuple) or len(hops) > MAX_HOPS:
            raise WireError("frame header: hops must be a short list of objects")
        read = hops[_unread(hops):]
        if (hops and not read) or any(not isinstance(h, dict) for h in read):  # the newest one is always read
            raise WireError("frame header: hops must be a short list of objects, the newest one read")
        expected = math.prod(self.shape) * _ITEMSIZE[self.dtype]
        if self.length != expected or self.length <= 0:
            raise WireError(f"frame header: length {self.length} does not match {self.dtype}{list(self.shape)}")
        if not 0 <= self.offset < self.length:
            raise WireError(f"frame header: chunk offset {self.offset} outside frame of {self.length} bytes")

    def chunk(self, offset: int, **changes: Any) -> "FrameHeader":
        return replace(self, offset=offset, **changes)


_HEADER_FIELDS = tuple(f.name for f in fields(FrameHeader) if f.name != "hops")


@dataclass
class Reassembly:
    """Chunks of one frame coming together; complete when every byte has arrived, in order."""

    header: FrameHeader
    buffer: bytes | bytearray = field(init=False)
    received: int = 0

    def __post_init__(self) -> None:
        self.buffer = bytearray()  # sized by the first chunk (a whole frame in one: that chunk itself)

    def add(self, header: FrameHeader, payload: bytes) -> bool:
        if header.offset != self.received:
            raise WireError(f"request {header.request} layer {header.layer}: chunk at {header.offset}, "
                            f"expected {self.received}")
        end = header.offset + len(payload)
        if end > self.header.length:
            raise WireError(f"request {header.request}: chunk overruns frame of {self.header.length} bytes")
        if end == self.header.length and not self.received:
            self.buffer = payload  # the frame in one chunk: its bytes, no copy
        else:
            if not self.buffer:
                self.buffer = bytearray(self.header.length)
            self.buffer[header.offset:end] = payload
        self.received = end
        if end == self.header.length:
            self.header = header  # the last chunk carries the sender's count and ready time
            return True
        return False


class Inbox:
    """Frames being reassembled, bounded: what a stream of chunks can make a process allocate.

    A frame's shape must be what the net's layer ``layer`` produces (``expected_shape(layer)``,
    None: no such layer), so its declared length is bounded by the net's largest activation; at most ``max_frames`` frames and
    ``max_bytes`` bytes are open at once, and a frame whose next chunk has not come within
    ``timeout_s`` is dropped (the oldest go first when a new frame needs room).
    """

    def __init__(self, expected_shape: Callable[[int], tuple[int, ...] | None], max_frames: int = 64,
                 max_bytes: int = 64 << 20, timeout_s: float = 10.0) -> None:
        self.expected_shape = expected_shape
        self.max_frames = max_frames
        self.max_bytes = max_bytes
        self.timeout_s = timeout_s
        self._open: dict[tuple, tuple[Reassembly, float]] = {}
        self.expired = 0

    @property
    def open_bytes(self) -> int:
        return sum(a.header.length for a, _t in self._open.values())

    def __len__(self) -> int:
        return len(self._open)

    def add(self, header: FrameHeader, payload: bytes) -> Reassembly | None:
        """The whole frame once its last chunk is in, else None; WireError for a bad chunk."""
        key = (header.request, header.layer, header.sender)
        now = time.monotonic()
        entry = self._open.get(key)
        if entry is None:
            want = self.expected_shape(header.layer)
            if want is None or tuple(header.shape) != tuple(want):
                raise WireError(f"request {header.request}: a frame of shape {list(header.shape)} for layer "
                                f"{header.layer}, the net's layer makes {None if want is None else list(want)}")
            if header.offset != 0:
                raise WireError(f"request {header.request} layer {header.layer}: chunk at "
                                f"{header.offset} with no frame open")
            self._make_room(header.length, now)
            entry = (Reassembly(header), now)
        asm = entry[0]
        if header.length != asm.header.length or header.route != asm.header.route:
            self._open.pop(key, None)
            raise WireError(f"request {header.request}: chunk disagrees with its frame's header")
        try:
            done = asm.add(header, payload)
        except WireError:
            self._open.pop(key, None)
            raise
        if done:
            self._open.pop(key, None)
            return asm
        self._open[key] = (asm, now)
        return None

    def _make_room(self, length: int, now: float) -> None:
        for k in [k for k, (_a, t) in self._open.items() if now - t > self.timeout_s]:
            del self._open[k]
            self.expired += 1
        while self._open and (len(self._open) >= self.max_frames or self.open_bytes + length > self.max_bytes):
            oldest = min(self._open, key=lambda k: self._open[k][1])
            del self._open[oldest]
            self.expired += 1
        if length > self.max_bytes:
            raise WireError(f"a {length}-byte frame exceeds the reassembly budget of {self.max_bytes} bytes")

    def drop(self, request: int) -> None:
        for k in [k for k in self._open if k[0] == request]:
            del self._open[k]


def chunk_bounds(length: int, chunk: int) -> list[tuple[int, int]]:
    """[(start, end), ...] covering ``length`` bytes in pieces of at most ``chunk``."""
    if chunk <= 0:
        raise ValueError("chunk size must be positive")
    return [(a, min(a + chunk, length)) for a in range(0, length, chunk)] or [(0, 0)]
