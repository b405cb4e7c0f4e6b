"""Members with their own identity: per-member and pair keys, seals a member can make only as
itself, credentials, the swarm's CA, and Zenoh access control under mutual TLS."""
from __future__ import annotations

import json
import time

import pytest

from splitinfer.core.auth import Rejected, Signer, Verifier
from splitinfer.core.keyring import COORD, MasterKeys, MemberKeys, member_key, pair_key
from splitinfer.core.messages import encode_msg

MASTER = b"members-test-master-secret-0123456789"


def _member(uav: int, n: int = 4) -> MemberKeys:
    """UAV ``uav``'s keyring as its worker holds it after the coordinator's ``keys`` message."""
    keys = MemberKeys(uav, member_key(MASTER, uav))
    keys.learn(MasterKeys(MASTER, n).pairs_of(uav))
    return keys


def test_keys_differ_per_member_and_pair_keys_are_shared_by_the_pair_alone():
    ks = [member_key(MASTER, u) for u in range(4)]
    assert len(set(ks)) == 4 and all(len(k) == 32 for k in ks)
    assert pair_key(MASTER, 1, 3) == pair_key(MASTER, 3, 1) != pair_key(MASTER, 1, 2)
    two = _member(2)
    assert two.channel(2, COORD) == two.channel(COORD, 2) == ks[2]
    assert two.channel(2, 3) == pair_key(MASTER, 2, 3)
    assert two.channel(3, 1) is None and two.channel(COORD, 3) is None  # channels of others: no key
    assert MasterKeys(MASTER, 4).channel(5, COORD) is None  # beyond the swarm


def test_a_member_seals_only_as_itself():
    two, one = _member(2), _member(1)
    coordinator = Verifier(MasterKeys(MASTER, 4), run="r")
    at_one = Verifier(one, run="r", me=1)
    frame, payload = b'{"h":1}', bytes(range(256)) * 40
    # as itself: UAV 1 and the coordinator accept it
    assert at_one.open(Signer(two, 2, "r").seal(frame, payload, 1), payload).sender == 2
    assert coordinator.open(Signer(two, 2, "r").seal(encode_msg("result"), b""), b"").sender == 2
    # as UAV 3, with every key UAV 2 holds: nobody accepts it
    forged_as_3 = Signer(MemberKeys(3, two.key, {1: two.channel(2, 1), 0: two.channel(2, 0)}), 3, "r")
    with pytest.raises(Rejected, match="bad-mac"):
        at_one.open(forged_as_3.seal(frame, payload, 1), payload)
    with pytest.raises(Rejected, match="bad-mac"):
        coordinator.open(forged_as_3.seal(encode_msg("result"), b""), b"")
    # as the coordinator, towards UAV 1: sealed under UAV 2's own key, not UAV 1's
    as_coord = Signer(MemberKeys(2, two.key), COORD, "r")
    with pytest.raises(Rejected, match="bad-mac"):
        at_one.open(Signer(_FakeCoord(two.key), COORD, "r").seal(encode_msg("stop"), b"", 1), b"")
    with pytest.raises(ValueError):  # its own keyring has no coordinator-to-UAV-1 channel at all
        as_coord.seal(encode_msg("stop"), b"", 1)
    assert at_one.rejections.to_json() == {"bad-mac": 2} and coordinator.rejections.to_json() == {"bad-mac": 1}


class _FakeCoord:
    """A keyring that answers every channel with one key: what a forger with UAV 2's key can do."""

    def __init__(self, key: bytes) -> None:
        self.key = key

    def channel(self, sender, receiver):
        return self.key


def test_a_third_member_can_neither_open_nor_replay_a_pairs_frames():
    two, three, one = _member(2), _member(3), _member(1)
    sealed = Signer(two, 2, "r").seal(b'{"secret-route":[2,3]}', b"activation", 3)
    assert b"secret-route" not in sealed  # the header is encrypted, not only authenticated
    with pytest.raises(Rejected, match="bad-mac"):
        Verifier(one, run="r", me=1).open(sealed, b"activation")  # UAV 1 holds no 2-3 key
    v3 = Verifier(three, run="r", me=3)
    assert v3.open(sealed, b"activation").body == b'{"secret-route":[2,3]}'
    with pytest.raises(Rejected, match="replay"):
        v3.open(sealed, b"activation")


def test_the_counter_is_the_nonce_and_the_clear_head_is_bound():
    from splitinfer.core.auth import TAG_BYTES

    two = _member(2)
    signer, v = Signer(two, 2, "r"), Verifier(MasterKeys(MASTER, 4), run="r")
    a, b = signer.seal(b"{}"), signer.seal(b"{}")
    assert a != b  # same message, next counter: another nonce, another ciphertext
    bad = bytearray(b)
    bad[TAG_BYTES + 3 + 4 + 8] ^= 1  # the clear sequence number: another nonce, the tag fails
    with pytest.raises(Rejected, match="bad-mac"):
        v.open(bytes(bad))
    run_field = TAG_BYTES + 3 + 4 + 8 + 8
    bad = bytearray(a)
    bad[run_field] ^= 1  # the clear run id: not covered by key or nonce, but by the sealed copy of the head
    with pytest.raises(Rejected, match="bad-mac"):
        v.open(bytes(bad))


def test_keys_message_hands_each_uav_its_pairs_and_the_seal_hides_them():
    from splitinfer.runtime.enrolment import Enrolment

    e = Enrolment(MASTER, "s", 4)
    msg = json.loads(e.keys_message(2))
    assert msg["uav"] == 2 and sorted(msg["pairs"]) == ["0", "1", "3"]
    assert bytes.fromhex(msg["pairs"]["3"]) == pair_key(MASTER, 2, 3)
    sealed = Signer(e.keys, COORD, "r").seal(e.keys_message(2), b"", 2)
    assert msg["pairs"]["3"].encode() not in sealed
    assert Verifier(MemberKeys(2, member_key(MASTER, 2)), run="r", me=2).open(sealed).body == e.keys_message(2)
    cred = e.credential([1, 2])
    assert MASTER.decode() not in cred.to_text() and sorted(cred.members) == [1, 2]


def test_credentials_round_trip_and_refuse_other_uavs(tmp_path, monkeypatch):
    from splitinfer.core.credential import ENV, Credential, issue, resolve
    from splitinfer.core.errors import UserError

    cred = issue(MASTER, [2])
    back = Credential.from_text(cred.to_text())
    assert back.members == {2: member_key(MASTER, 2)} and back.link == cred.link and back.tls is None
    path = tmp_path / "uav2.key"
    path.write_text(cred.to_text())
    assert resolve(str(path), [2]).members == cred.members
    with pytest.raises(UserError, match="for UAV 2, not 3"):
        resolve(str(path), [3])
    with pytest.raises(UserError, match="not a splitinfer credential"):
        Credential.from_text("hello")
    monkeypatch.delenv("SPLITINFER_SECRET", raising=False)
    monkeypatch.delenv(ENV, raising=False)
    with pytest.raises(UserError, match="no credential"):
        resolve(None, [2])
    monkeypatch.setenv(ENV, cred.to_text())
    assert resolve(None, [2]).members == cred.members


def test_the_ca_comes_from_the_master_and_names_each_member():
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

    from splitinfer.core.pki import Authority

    a, b = Authority(MASTER), Authority(MASTER)
    leaf = x509.load_pem_x509_certificate(b.issue("uav-2").cert_pem.encode())
    a.cert.public_key().verify(leaf.signature, leaf.tbs_certificate_bytes, ec.ECDSA(leaf.signature_hash_algorithm))
    assert leaf.issuer == a.cert.subject and b.issue("uav-2").common_name() == "uav-2"
    assert Authority(b"another master secret!!").cert.public_key() != a.cert.public_key()


def test_access_control_names_what_each_member_may_subscribe_to():
    from devices.zacl import access_control

    acl = access_control("s", 3)
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["own-uav-2"]["key_exprs"] == ["splitinfer/s/ctl/2", "splitinfer/s/data/2", "splitinfer/s/alive/2"]
    assert acl["default_permission"] == "deny"
    own = [p for p in acl["policies"] if p["subjects"] == ["uav-2"]]
    assert [p["rules"] for p in own] == [["own-uav-2"]]
    assert "declare_subscriber" not in rules["uav-puts"]["messages"]


def test_under_mutual_tls_a_member_cannot_subscribe_to_another_uavs_data_and_a_stranger_cannot_link():
    """Four sessions of a mesh, each holding the rules: UAV 2's subscription to UAV 3's data key
    gets nothing while UAV 3's gets every sample; a session with another CA's certificate links nowhere."""
    from devices.zacl import access_control
    from devices.zconf import free_tcp_port, open_session
    from splitinfer.core.pki import Authority, member_name

    ca, acl = Authority(MASTER), access_control("s", 4)
    hub = f"tls/127.0.0.1:{free_tcp_port()}"
    got = {"uav-3": 0, "uav-2 (data/3)": 0, "uav-2 (**)": 0, "uav-2 (own ctl)": 0, "stranger": 0}

    def count(name):
        return lambda _s: got.__setitem__(name, got[name] + 1)

    def member(uav, listen=("tls/127.0.0.1:0",), connect=(hub,), authority=ca):
        return open_session(list(listen), list(connect), tls=authority.issue(member_name(uav)), access=acl,
                            shared_memory=False)

    sessions = [member(None, [hub], [])]
    try:
        coord, sender, three, insider = sessions[0], member(0), member(3), member(2)
        sessions += [sender, three, insider]
        subs = [three.declare_subscriber("splitinfer/s/data/3", count("uav-3")),
                insider.declare_subscriber("splitinfer/s/data/3", count("uav-2 (data/3)")),
                insider.declare_subscriber("splitinfer/s/**", count("uav-2 (**)")),
                insider.declare_subscriber("splitinfer/s/ctl/2", count("uav-2 (own ctl)"))]
        stranger = member(2, listen=(), authority=Authority(b"not this swarm's master secret"))
        sessions.append(stranger)
        subs.append(stranger.declare_subscriber("splitinfer/s/**", count("stranger")))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(list(insider.info.peers_zid())) < 3:
            time.sleep(0.05)
        time.sleep(0.5)
        for _ in range(20):
            sender.put("splitinfer/s/data/3", b"activation")
            coord.put("splitinfer/s/ctl/2", b"slot")
        time.sleep(1.0)
        # its ** subscription is refused by every peer: it sees only what its own ctl/2 one lets in
        assert got == {"uav-3": 20, "uav-2 (data/3)": 0, "uav-2 (**)": 20, "uav-2 (own ctl)": 20, "stranger": 0}, got
        assert list(stranger.info.peers_zid()) == []
    finally:
        for s in sessions:
            s.close()
