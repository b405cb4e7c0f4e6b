"""Strangers and forgers against a live swarm (launch in a subprocess, 3-UAV LeNet).

- an outsider without the secret connects to the hub endpoint it sees in ``ps``: it reads
  nothing and nothing it sends arrives;
- an insider past the Zenoh layer (it has the link password, not the frame key) forges results,
  failures, stops and hellos, replays real frames it captured, and throws a few thousand random
  and mutated samples at the coordinator's and every worker's keys: all rejected and counted,
  and the run still completes every request with the unsplit model's logits.
"""
from __future__ import annotations

import json
import random
import time

import pytest

from conftest import hub_of, kill_leftovers, launch_under_attack, unsplit_classes, until_first_slot

SECRET = "attack-test-secret-0123456789abcdef"


def _session(hub: str, password: bool):
    """A peer like the swarm's own (same link lease, credentials to accept links), with or without
    the Zenoh link password; the frame key is never used. The insider listens too: of two peers
    only the greater id dials, so a worker may have to reach it."""
    from devices.zconf import open_session

    return open_session(listen=["tcp/127.0.0.1:0"] if password else [], connect=[hub],
                        secret=SECRET.encode() if password else None)


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    from splitinfer.core.auth import Signer
    from splitinfer.core.messages import encode_msg

    proc, out, _ = launch_under_attack(tmp_path_factory.mktemp("attack"), SECRET, 3)
    facts: dict = {}
    try:
        hub = hub_of(proc.pid, SECRET)
        until_first_slot(proc)
        import zenoh

        # the outsider: reads, and writes, with no secret
        read: list[str] = []
        outsider_reader = _session(hub, password=False)
        outsider_reader.declare_subscriber("splitinfer/**", lambda s: read.append(str(s.key_expr)))
        outsider = _session(hub, password=False)
        for r in range(60):
            outsider.put("splitinfer/swarm/up", b"", attachment=encode_msg(
                "result", request=r, uav=0, capture_t=0.0, decision_t=0.001, decided=3, dtype="float32",
                shape=[1, 10], hops=[]))
        outsider.put("splitinfer/swarm/up", b"", attachment=b'{"v":1,"type":"failed"}')
        # the insider: captures real samples, then forges, replays and fuzzes
        stolen: list[tuple[str, bytes, bytes]] = []
        insider = _session(hub, password=True)
        up, ctl, data = "splitinfer/swarm/up", "splitinfer/swarm/ctl/", "splitinfer/swarm/data/"
        keys = [up] + [ctl + str(u) for u in range(3)] + [data + str(u) for u in range(3)]
        # REMOTE: the insider's own capture subscriber below matches every key, so a publisher that
        # may deliver locally reports "matching" before any link to a worker exists (under load the
        # gossip links come seconds later, and samples put before then reach nobody)
        pubs = {k: insider.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK,
                                             allowed_destination=zenoh.Locality.REMOTE) for k in keys}

        def iput(key, payload, attachment=None):  # blocks, not drops, when queues fill on a busy host
            pubs[key].put(payload, attachment=attachment)

        insider.declare_subscriber("splitinfer/swarm/**", lambda s: stolen.append(
            (str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment else b"")))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and not all(p.matching_status.matching for p in pubs.values()):
            time.sleep(0.1)
        facts["reached"] = [k for k, p in pubs.items() if p.matching_status.matching]
        facts["reach_s"] = time.monotonic() - t0
        facts["peers"] = len(list(insider.info.peers_zid()))  # links the insider holds, for the message below
        while time.monotonic() - t0 < 60 and len([k for k, _p, _a in stolen if "/data/" in k]) < 5:
            time.sleep(0.1)
        forger = Signer(b"not the swarm secret, a guess", 0)
        sent = {"forged": 0, "replayed": 0, "fuzz": 0}
        for r in range(60):  # forged results, sealed with the wrong key
            body = encode_msg("result", request=r, uav=2, capture_t=0.0, decision_t=0.001, decided=3,
                              dtype="float32", shape=[1, 10], hops=[])
            iput(up, bytes(40), attachment=forger.seal(body, bytes(40)))
            sent["forged"] += 1
        for u in range(3):
            iput(ctl + str(u), b"", attachment=forger.seal(encode_msg("stop")))
            iput(ctl + str(u), b"", attachment=encode_msg("stop"))  # the old, unsealed form
            sent["forged"] += 2
        iput(up, b"", attachment=encode_msg("hello", uav="zero", device="rpi-560", pid=1))
        iput(up, b"", attachment=b'{"v":1,"type":"failed"}')
        sent["forged"] += 2
        snapshot = [x for x in stolen if x[0] in pubs]
        for key, payload, att in snapshot:  # replayed, exactly as captured
            iput(key, payload, attachment=att)
            sent["replayed"] += 1
        rng = random.Random(11)
        for n in range(3000):  # random and mutated samples
            if snapshot and n % 2:
                key, payload, att = rng.choice(snapshot)
                att, payload = bytearray(att), bytearray(payload)
                for _ in range(rng.randint(1, 4)):
                    target = att if (rng.random() < 0.7 or not payload) else payload
                    if target:
                        target[rng.randrange(len(target))] ^= 1 << rng.randrange(8)
                if rng.random() < 0.2:
                    att = att[: rng.randrange(len(att) + 1)]
                iput(key, bytes(payload), attachment=bytes(att))
            else:
                iput(rng.choice(keys), rng.randbytes(rng.randint(0, 200)),
                            attachment=rng.randbytes(rng.randint(0, 300)) if rng.random() < 0.9 else None)
            sent["fuzz"] += 1
        for p in pubs.values():
            p.undeclare()
        facts.update(read=list(read), sent=sent, stolen=len(snapshot), attack_s=time.monotonic() - t0)
        stdout, stderr = proc.communicate(timeout=240)
        facts.update(rc=proc.returncode, stderr=stderr, stdout=stdout)
        for s in (outsider_reader, outsider, insider):
            s.close()
    finally:
        kill_leftovers(proc, ())
    facts["run"] = json.loads(out.read_text()) if out.exists() else None
    return facts


def test_outsider_without_the_secret_reads_nothing_and_injects_nothing(attacked):
    assert attacked["read"] == [], attacked["read"][:5]
    run = attacked["run"]
    assert run is not None, attacked["stderr"][-2000:]
    assert run["summary"]["completed"] == 60


def test_forged_replayed_and_fuzzed_samples_are_rejected_and_the_run_still_serves(attacked):
    run = attacked["run"]
    assert run is not None, attacked["stderr"][-2000:]
    assert attacked["stolen"] > 0 and attacked["sent"]["fuzz"] == 3000
    assert len(attacked["reached"]) == 7, (attacked["reached"], attacked["reach_s"], attacked["peers"])  # the coordinator and every worker's keys, remotely
    reqs = run["requests"]
    assert [r["status"] for r in reqs] == ["completed"] * 60, [r["reason"] for r in reqs if r["status"] != "completed"]
    assert all(r["matches_reference"] for r in reqs)  # no forged result was counted
    assert [r["decided"] for r in reqs] == unsplit_classes(reqs, seed=4)  # what the unsplit model decides
    rejected = run["summary"]["rejected"]
    assert rejected.get("bad-mac", 0) >= 60  # the forged results at least
    assert rejected.get("replay", 0) >= 1  # frames and messages replayed with their stolen headers
    assert rejected.get("unsealed", 0) >= 3
    assert sum(rejected.values()) >= 3000, (rejected, f"attack took {attacked['attack_s']:.1f} s",
                                             sorted(run['summary']['workers']),
                                             {u: w.get('rejected') for u, w in run['summary']['workers'].items()})
    assert attacked["rc"] == 0
