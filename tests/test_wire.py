"""The frame format: headers round-trip, bad frames are rejected, chunks reassemble exactly."""
from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from splitinfer.wire import (WIRE_VERSION, FrameHeader, Reassembly, WireError, bytes_tensor, chunk_bounds,
                             decode_msg, encode_msg, tensor_bytes)


def header(**kw) -> FrameHeader:
    base = dict(run="r1", request=7, source=0, route=(0, 1, 1, 2, 2), layer=1, dtype="float32",
                shape=(1, 6, 14, 14), length=6 * 14 * 14 * 4, sender=0, dest=1, capture_t=1.5)
    return FrameHeader(**{**base, **kw})


def test_header_round_trips_with_route_and_hops():
    h = header(hops=({"k": "cpu", "uav": 0, "layers": [1]},), ready_t=2.0, sent_bytes=4704)
    back = FrameHeader.from_bytes(h.to_bytes())
    assert back == h
    assert back.route == (0, 1, 1, 2, 2) and back.v == WIRE_VERSION


@pytest.mark.parametrize("change, words", [
    ({"v": WIRE_VERSION + 1}, "version"),
    ({"length": 100}, "length"),
    ({"layer": 9}, "outside route"),
    ({"dtype": "complex64"}, "dtype"),
    ({"route": []}, "route"),
])
def test_bad_headers_are_rejected(change, words):
    d = json.loads(header().to_bytes())
    d.update(change)
    with pytest.raises(WireError, match=words):
        FrameHeader.from_bytes(json.dumps(d).encode())


def test_garbage_is_rejected():
    with pytest.raises(WireError):
        FrameHeader.from_bytes(b"\xff not json")
    with pytest.raises(WireError):
        decode_msg(b'{"type": "x", "v": 99}')
    assert decode_msg(encode_msg("ack", request=3))["request"] == 3


def test_reassembly_needs_every_chunk_in_order():
    h = header()
    data = bytes(range(256)) * (h.length // 256) + bytes(h.length % 256)
    asm = Reassembly(h)
    parts = chunk_bounds(h.length, 1000)
    for a, b in parts[:-1]:
        assert not asm.add(h.chunk(a), data[a:b])
    a, b = parts[-1]
    assert asm.add(h.chunk(a, sent_bytes=h.length), data[a:b])
    assert bytes(asm.buffer) == data and asm.header.sent_bytes == h.length
    skip = Reassembly(h)
    with pytest.raises(WireError, match="expected 0"):
        skip.add(h.chunk(1000), data[1000:2000])


@settings(max_examples=50, deadline=None)
@given(length=st.integers(1, 200_000), chunk=st.integers(1, 70_000))
def test_chunks_cover_the_frame_exactly(length, chunk):
    parts = chunk_bounds(length, chunk)
    assert parts[0][0] == 0 and parts[-1][1] == length
    assert all(b - a <= chunk and b > a for a, b in parts)
    assert all(p[1] == q[0] for p, q in zip(parts, parts[1:]))


def test_tensor_bytes_round_trip_is_bitwise():
    x = torch.randn(1, 16, 5, 5)
    dtype, shape, raw = tensor_bytes(x)
    y = bytes_tensor(dtype, shape, bytearray(raw))
    assert torch.equal(x, y) and y.dtype == torch.float32
    with pytest.raises(WireError):
        bytes_tensor(dtype, (1, 16, 5, 4), raw)


def test_a_frame_in_one_chunk_becomes_a_tensor_over_the_received_bytes_without_a_copy():
    x = torch.randn(1, 64, 27, 27)
    dtype, shape, raw = tensor_bytes(x)
    h = dataclasses.replace(header(), dtype=dtype, shape=shape, length=len(raw))
    asm = Reassembly(h)
    assert asm.add(h.chunk(0, sent_bytes=len(raw)), raw) and asm.buffer is raw
    with warnings.catch_warnings(record=True) as seen:  # torch's warning about read-only memory is expected
        y = bytes_tensor(dtype, shape, asm.buffer)
    assert not seen
    start = np.frombuffer(raw, dtype=np.uint8).ctypes.data
    assert y.data_ptr() == start and torch.equal(x, y)


def test_header_is_frozen_and_versioned():
    h = header()
    with pytest.raises(dataclasses.FrozenInstanceError):
        h.layer = 2  # type: ignore[misc]
    assert "auth" not in json.loads(h.to_bytes())  # the seal is around the header (splitinfer.auth)
