"""Seals, replay windows, message schemas and bounded reassembly: what a stranger's bytes can do."""
from __future__ import annotations

import json
import time

import pytest

from splitinfer.core.auth import TAG_BYTES, WINDOW, Rejected, Rejections, Signer, Verifier
from splitinfer.core.keyring import COORD
from splitinfer.core.messages import check_msg, decode_msg, encode_msg
from splitinfer.core.wire import FrameHeader, Inbox, WireError

SECRET = b"0123456789abcdef-test-secret"


def test_sealed_messages_open_and_any_change_is_rejected():
    signer = Signer(SECRET, 2, run="r1")
    v = Verifier(SECRET, run="r1")
    body, payload = encode_msg("result", request=3), b"\x00logits"
    sealed = v.open(signer.seal(body, payload), payload)
    assert (sealed.sender, sealed.run, sealed.body) == (2, "r1", body)
    att = signer.seal(body, payload)
    for bad_att, bad_payload in ((att, payload + b"x"),  # activation bytes changed
                                 (att[:-3] + b"99}", payload),  # header / message changed
                                 (bytes(TAG_BYTES) + att[TAG_BYTES:], payload)):  # made-up tag
        with pytest.raises(Rejected) as exc:
            v.open(bad_att, bad_payload)
        assert exc.value.reason == "bad-mac"
    with pytest.raises(Rejected, match="bad-mac"):  # sealed with another secret
        v.open(Signer(b"another secret, not ours", 2, run="r1").seal(body), b"")
    with pytest.raises(Rejected, match="unsealed"):  # the pre-auth format: bare JSON
        v.open(body, b"")
    assert v.rejections.to_json() == {"bad-mac": 4, "unsealed": 1}


def test_one_flipped_bit_anywhere_in_a_large_activation_is_rejected():
    """The tag covers every byte of a payload of the size VGG16 hops carry, not only its start."""
    import os

    signer, v = Signer(SECRET, 1, run="r1"), Verifier(SECRET, run="r1")
    body, payload = b'{"h":1}', os.urandom(1_605_632)
    assert v.open(signer.seal(body, payload), payload).body == body
    for at in (0, len(payload) // 2, len(payload) - 1):
        att = signer.seal(body, payload)
        bad = bytearray(payload)
        bad[at] ^= 1
        with pytest.raises(Rejected, match="bad-mac"):
            v.open(att, bytes(bad))
    att = signer.seal(body, b"")  # an empty payload is not the same as one zero byte
    with pytest.raises(Rejected, match="bad-mac"):
        v.open(att, b"\0")
    old = b"SI2" + signer.seal(body)[TAG_BYTES + 3:]  # the Poly1305 seals before this format
    with pytest.raises(Rejected, match="unsealed"):
        v.open(bytes(TAG_BYTES) + old, b"")


def test_replays_and_other_runs_are_rejected():
    signer = Signer(SECRET, 1, run="r1")
    v = Verifier(SECRET, run="r1")
    first = signer.seal(b"{}")
    v.open(first)
    with pytest.raises(Rejected, match="replay"):
        v.open(first)  # the same sample again: a stolen, replayed frame
    later = [signer.seal(b"{}") for _ in range(WINDOW + 5)]
    for att in reversed(later[-100:]):  # reordered by threads: fine
        v.open(att)
    with pytest.raises(Rejected, match="replay"):
        v.open(later[0])  # older than the window
    with pytest.raises(Rejected, match="other-run"):
        v.open(Signer(SECRET, 1, run="r0").seal(b"{}"))
    assert v.rejections.to_json() == {"other-run": 1, "replay": 2}


def test_only_the_rosters_live_session_is_known():
    v = Verifier(SECRET, run="r1")
    old, new = Signer(SECRET, 0, run="r1"), Signer(SECRET, 0, run="r1")
    v.roster = {0: new.sid, COORD: "x"}
    assert v.known(v.open(new.seal(b"{}")))
    assert not v.known(v.open(old.seal(b"{}")))  # a previous process of UAV 0
    assert v.rejections.to_json() == {"unknown-sender": 1}
    v.roster.pop(0)  # UAV 0 declared lost: its late samples are a former member's, not an outsider's
    assert not v.known(v.open(new.seal(b"{}")))
    assert v.rejections.to_json() == {"unknown-sender": 1, "former-member": 1}


def test_rejections_count_per_reason():
    r = Rejections()
    for reason in ("replay", "replay", "bad-mac"):
        r.count(reason)
    assert r.to_json() == {"bad-mac": 1, "replay": 2} and r.total == 3


@pytest.mark.parametrize("raw, words", [
    (b'{"v":1,"type":"failed"}', "without 'request'"),  # crashed launch with a KeyError
    (b'{"v":1,"type":"hello","uav":"zero","device":"rpi-560","pid":1,"memory_bytes":1,"mults_per_s":1}',
     "bad 'uav'"),  # killed the coordinator's receive thread
    (b'{"v":1,"type":"result","request":1,"uav":0,"capture_t":"x"}', "capture_t"),
    (b'{"v":1,"type":"launch_missiles"}', "unexpected message type"),
    (b'{"v":1,"type":"failed","request":-4,"uav":0,"reason":"x"}', "bad 'request'"),
])
def test_malformed_messages_are_rejected_by_schema(raw, words):
    with pytest.raises(WireError, match=words):
        check_msg(decode_msg(raw))


def test_a_stop_is_not_accepted_where_only_acks_are():
    with pytest.raises(WireError, match="unexpected"):
        check_msg(decode_msg(encode_msg("stop")), allowed=("ack",))
    assert check_msg(decode_msg(encode_msg("ack", request=1, layer=2, uav=0)), allowed=("ack",))["layer"] == 2


def _header(**kw) -> FrameHeader:
    base = dict(run="r1", request=7, source=0, route=(0, 1, 1), layer=1, dtype="float32",
                shape=(1, 6, 14, 14), length=6 * 14 * 14 * 4, sender=0, dest=1, capture_t=1.5)
    return FrameHeader(**{**base, **kw})


def test_huge_declared_frames_allocate_nothing():
    """Two 100-byte chunks claiming 512 MiB frames grew a worker by 1 GB before."""
    inbox = Inbox(lambda layer: {1: (1, 6, 14, 14), 2: (1, 16, 5, 5)}.get(layer))
    huge = _header(shape=(1, 128, 1024, 1024), length=512 << 20)
    for request in (1, 2):
        with pytest.raises(WireError, match="the net's layer makes"):
            inbox.add(dataclass_replace(huge, request=request), b"x" * 100)
    assert len(inbox) == 0 and inbox.open_bytes == 0
    with pytest.raises(WireError, match="makes None"):  # a layer the net does not have
        inbox.add(dataclass_replace(_header(), layer=9, route=(0,) * 10), b"")


def dataclass_replace(h, **kw):
    import dataclasses

    return dataclasses.replace(h, **kw)


def test_open_frames_are_bounded_in_count_bytes_and_time():
    h = _header()
    inbox = Inbox(lambda layer: (1, 6, 14, 14), max_frames=4, max_bytes=3 * h.length, timeout_s=0.2)
    for request in range(10):  # first chunks only, never completed
        inbox.add(dataclass_replace(h, request=request), b"\0" * 100)
        assert len(inbox) <= 3 and inbox.open_bytes <= 3 * h.length
    assert inbox.expired == 7
    time.sleep(0.25)
    inbox.add(dataclass_replace(h, request=99), b"\0" * 100)
    assert len(inbox) == 1  # the stale ones went
    done = Inbox(lambda layer: (1, 6, 14, 14))
    assert done.add(h, b"\1" * h.length).buffer == bytearray(b"\1" * h.length)


@pytest.mark.parametrize("change", [
    {"shape": ["a", 2]}, {"request": "7"}, {"route": "01"}, {"hops": {"k": 1}}, {"capture_t": "now"},
    {"sender": -1}, {"shape": [1, -5]}, {"layer": True},
])
def test_header_fields_have_types_and_ranges(change):
    d = json.loads(_header().to_bytes())
    d.update(change)
    with pytest.raises(WireError):
        FrameHeader.from_bytes(json.dumps(d).encode())


def test_a_zenoh_session_without_the_secret_cannot_link_read_or_write():
    from devices.zconf import free_tcp_port, open_session

    hub_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    got: list[bytes] = []
    with open_session([hub_ep], secret=SECRET) as hub:
        sub = hub.declare_subscriber("t/**", lambda s: got.append(s.payload.to_bytes()))
        for secret, name in ((None, b"rogue"), (b"a guessed secret, not ours", b"guess"), (SECRET, b"member")):
            read: list[int] = []
            with open_session(connect=[hub_ep], secret=secret) as peer:
                peer_sub = peer.declare_subscriber("h/**", lambda s: read.append(1))
                deadline = time.monotonic() + (3.0 if secret == SECRET else 1.0)
                while time.monotonic() < deadline and not (secret == SECRET and read):
                    peer.put("t/x", name)
                    hub.put("h/y", b"activation")
                    time.sleep(0.1)
                peer_sub.undeclare()
            assert bool(read) == (secret == SECRET), name
        sub.undeclare()
    assert set(got) == {b"member"}
