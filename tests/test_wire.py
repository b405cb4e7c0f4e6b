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

from splitinfer.core.messages import decode_msg, encode_msg
from splitinfer.core.wire import FrameHeader, Reassembly, WIRE_VERSION, WireError, bytes_tensor, chunk_bounds, tensor_bytes


def header(**kw) -> FrameHeader:
    base = dict(run="r1", request=7, source=0, route=(0, 1, 1, 2, 2), layer=1, dtype="float32",
                shape=(1, 6, 14, 14), length=6 * 14 * 14 * 4, sender=0, dest=1, capture_t=1.5)
    return FrameHeader(**{**base, **kw})


def test_header_round_trips_with_route_and_hops():
    h = header(hops=({"k": "cpu", "uav": 0, "layers": [1]},), ready_t=2.0, sent_bytes=4704)
    back = FrameHeader.from_bytes(h.to_bytes())
    assert back == h
    assert back.route == (0, 1, 1, 2, 2) and back.v == WIRE_VERSION


def test_earlier_hop_records_travel_unread_and_read_back_in_order_at_the_end():
    """Each UAV reads only the newest record (the transfer it adds to); the earlier ones pass on
    as they came, and the result reads them all, in order."""
    from splitinfer.core.wire import EarlierHops, hop_records

    story = [{"k": "tx", "from": 0, "to": 1, "n": 1}, {"k": "cpu", "uav": 1, "n": 2}, {"k": "tx", "from": 1, "n": 3}]
    back = FrameHeader.from_bytes(header(hops=tuple(story)).to_bytes())
    assert isinstance(back.hops[0], EarlierHops) and back.hops[1:] == (story[-1],)
    assert b'"n":1' in back.hops[0].raw and b'"n":3' not in back.hops[0].raw
    more = [{"k": "cpu", "uav": 2, "n": 4}, {"k": "tx", "from": 2, "n": 5}]
    again = FrameHeader.from_bytes(back.chunk(0, hops=(*back.hops, *more)).to_bytes())
    assert hop_records(again.hops) == story + more
    assert hop_records(header(hops=tuple(story[:1])).hops) == story[:1]  # one record: nothing earlier


def test_earlier_hop_records_are_bounded_need_a_newest_one_and_must_read_as_objects():
    from splitinfer.core.wire import MAX_EARLIER_HOPS_BYTES, MAX_HOPS, EarlierHops, hop_records

    raw = header(hops=({"k": "cpu"},)).to_bytes()
    with pytest.raises(WireError, match="earlier hop records"):
        FrameHeader.from_bytes(raw + b"\n" + b"1" * (MAX_EARLIER_HOPS_BYTES + 1))
    no_newest = json.loads(raw)
    no_newest["hops"] = []
    with pytest.raises(WireError, match="hops"):
        FrameHeader.from_bytes(json.dumps(no_newest).encode() + b'\n{"k":"cpu"}')
    with pytest.raises(WireError, match="not JSON"):
        hop_records((EarlierHops(b'{"k":'), {"k": "tx"}))
    with pytest.raises(WireError, match="objects"):
        hop_records((EarlierHops(b"1,2"), {"k": "tx"}))
    many = b",".join([b'{"k":"cpu"}'] * MAX_HOPS)  # as many as a header may hold, unread: too many once read
    with pytest.raises(WireError, match="at most"):
        hop_records((EarlierHops(many), {"k": "tx"}))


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
    assert "auth" not in json.loads(h.to_bytes())  # the seal is around the header (splitinfer.core.auth)
