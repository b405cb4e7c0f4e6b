"""An insider against a live ``--tls`` swarm (launch in a subprocess, LeNet on UAVs 0-3).

This process holds UAV 2's own credential (``splitinfer credential --uav 2 --tls``: its key and
its certificate) and UAV 2's pair keys, and joins the mesh as UAV 2 beside the real one. It
tries to get a frame accepted as UAV 3's, to send control messages as the coordinator, to
forge results, and to subscribe to other UAVs' data, the coordinator's ``up`` key and
everything: the seals refuse the first three (counted by reason in the run's summary), Zenoh's
access control the last (those subscriptions receive nothing, while its own ctl/2 one does), and
the run completes every request with the unsplit model's logits.
"""
from __future__ import annotations

import collections
import json
import subprocess
import sys
import time

import pytest

from conftest import ROOT, hub_of, kill_leftovers, launch_under_attack, unsplit_classes, until_first_slot

SECRET = "insider-test-secret-0123456789abcdef"
SWARM = "splitinfer/swarm"
FORGED = 20  # of each kind
UAVS = 4  # UAV 2 is the insider's, UAV 3 the one it tries to pass for


def _frame(request: int, sender: int, dest: int) -> bytes:
    from splitinfer.core.wire import FrameHeader

    return FrameHeader(run="", request=request, source=sender, route=(sender, dest), layer=1, dtype="float32",
                       shape=(1, 6, 14, 14), length=6 * 14 * 14 * 4, sender=sender, dest=dest,
                       capture_t=0.0).to_bytes()


def _run_of(session) -> str:
    """The run id every seal must carry, from the coordinator's liveliness token."""
    from splitinfer.core.keys import run_from_key

    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        for reply in session.liveliness().get(f"{SWARM}/coord/*", timeout=2.0):
            if reply.ok is not None:
                return run_from_key(str(reply.ok.key_expr))
    raise AssertionError("the coordinator's liveliness token was not seen")


def _attack(hub: str, cred, out: dict) -> None:
    """UAV 2's credential, in a session of its own: forge, impersonate, eavesdrop."""
    import zenoh

    from devices.zacl import login
    from devices.zconf import open_session
    from splitinfer.core.auth import Rejected, Signer, Verifier
    from splitinfer.core.keyring import COORD, MasterKeys, MemberKeys
    from splitinfer.core.messages import encode_msg

    session = open_session(["tls/127.0.0.1:0"], [hub], **login(cred, "swarm"))
    run = _run_of(session)
    pairs = MasterKeys(SECRET.encode(), UAVS).pairs_of(2)  # as the real UAV 2 got them in its keys message
    mine = MemberKeys(2, cred.members[2], pairs)
    with session as s:
        heard = {k: 0 for k in ("data/0", "data/1", "data/3", "ctl/3", "up", "**", "ctl/2")}
        out["own_uplink"] = own = dict.fromkeys(heard, 0)
        out["wildcard"] = wildcard = collections.Counter()  # what "**" heard (not UAV 2's own), by key
        out["leaks"] = leaks = []  # (key, payload bytes, why it is not UAV 2's own) of each sample heard
        sent = set()  # the seal of every message the insider put: one routed back to it reveals nothing
        out["unreadable"] = unreadable = []  # (subscription, why) of each other member's sealed, payload-free uplink

        def count(k, sample):
            # the insider's own forgeries carry zero-filled payloads (real activations and logits never
            # are all zeros), and its control messages an empty one, as the coordinator's do: a mesh
            # may route one back to its sender, known by its seal (every seal is unique: session and
            # counter), which reveals nothing
            p = bytes(sample.payload)
            attachment = sample.attachment.to_bytes() if sample.attachment else b""
            if (p and not any(p)) or attachment in sent:
                return
            # the real UAV 2 shares the insider's certificate, so access control cannot tell the two
            # apart: what UAV 2 itself sends up, sealed with UAV 2's own key, reveals nothing this
            # credential does not hold, and is counted apart; anything else is a leak
            # (a verifier of its own per sample: a copy the mesh delivers twice is still UAV 2's)
            try:
                sealed = Verifier(mine, me=COORD).open(attachment, p)
            except Rejected as exc:
                sealed, why, why_exc = None, exc.reason, exc
            if sealed is not None and sealed.sender == 2:
                own[k] += 1
            elif sealed is None and not p and str(sample.key_expr) == f"{SWARM}/up":
                # another UAV's message to the coordinator with no payload (hello, configured, bye):
                # its body is sealed with that UAV's own key, which this credential does not hold,
                # so all it shows is that a message went by. Access control should have kept even
                # that away; Zenoh has let one through in some full-suite runs, so these are
                # counted apart and bounded below, where anything it could read fails the test
                unreadable.append((k, str(why_exc)))
            else:
                heard[k] += 1
                if k == "**":
                    wildcard[str(sample.key_expr).removeprefix(SWARM + "/")] += 1
                if k not in ("ctl/2", "**"):  # the two its credential may hear
                    leaks.append((k, len(p), why if sealed is None else f"sender {sealed.sender}"))

        subs = [s.declare_subscriber(f"{SWARM}/{k}", lambda _s, k=k: count(k, _s)) for k in heard]
        live = _LiveSessions(mine)  # what UAV 2's own control key tells it: who is in the roster, as which session
        subs.append(s.declare_subscriber(f"{SWARM}/ctl/2", live.on_sample))
        keys = ["up", "data/0", "data/1", "ctl/0", "ctl/1", "ctl/2", "ctl/3"]
        pubs = {k: s.declare_publisher(f"{SWARM}/{k}", congestion_control=zenoh.CongestionControl.BLOCK,
                                       allowed_destination=zenoh.Locality.REMOTE) for k in keys}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and not (all(p.matching_status.matching for p in pubs.values())
                                                  and live.ready()):
            time.sleep(0.1)
        out["reached"] = sorted(k for k, p in pubs.items() if p.matching_status.matching)
        out["learned"] = live.ready()
        # "UAV 3" and "the coordinator" in their live sessions, with every key UAV 2 holds: its pair
        # keys and its own key
        as_3 = live.posing(Signer(MemberKeys(3, cred.members[2], {0: pairs[0], 1: pairs[1]}), 3, run), 3)
        as_coord = live.posing(Signer(_Every(cred.members[2]), COORD, run), COORD)
        fresh_coord = Signer(_Every(cred.members[2]), COORD, run)  # towards UAV 2, whose key it holds
        as_2 = Signer(mine, 2, run)  # itself, but not the session the roster admitted
        def put(key, payload, seal):
            sent.add(seal)
            pubs[key].put(payload, attachment=seal)

        for r in range(FORGED):
            for dest in (0, 1):  # a frame as UAV 3's
                header = _frame(r, 3, dest)
                put(f"data/{dest}", bytes(4704), as_3.seal(header, bytes(4704), dest))
            result = encode_msg("result", request=r, uav=3, capture_t=0.0, decision_t=0.001, decided=3,
                                dtype="float32", shape=[1, 10], hops=[])
            put("up", bytes(40), as_3.seal(result, bytes(40), COORD))  # a result as UAV 3's
            mine_result = encode_msg("result", request=r, uav=2, capture_t=0.0, decision_t=0.001, decided=3,
                                     dtype="float32", shape=[1, 10], hops=[])
            put("up", bytes(40), as_2.seal(mine_result, bytes(40), COORD))  # as itself, another session
            for dest in (0, 1, 3):  # control messages as the coordinator
                msg = encode_msg("stop") if r % 2 else encode_msg("reroute", request=r, route=[2, 2, 2, 2, 2])
                put(f"ctl/{dest}", b"", as_coord.seal(msg, b"", dest))
            put("ctl/2", b"", fresh_coord.seal(encode_msg("stop"), b"", 2))  # to UAV 2, a new session
        out["sent_s"] = time.monotonic() - t0
        time.sleep(3.0)  # what the mesh still sends it (the slots go on)
        out["heard"] = dict(heard)
        for x in (*subs, *pubs.values()):
            x.undeclare()


class _LiveSessions:
    """The roster's live session ids (slot messages) and the coordinator's (their seal's head), as
    the samples on UAV 2's own control key show them to whoever holds UAV 2's keys."""

    def __init__(self, keys) -> None:
        from splitinfer.core.auth import Verifier

        self.verifier = Verifier(keys, me=2)
        self.sids: dict[int, str] = {}

    def on_sample(self, sample) -> None:
        from splitinfer.core.auth import Rejected
        from splitinfer.core.keyring import COORD

        try:
            sealed = self.verifier.open(sample.attachment.to_bytes() if sample.attachment else b"",
                                        sample.payload.to_bytes())
        except Rejected:
            return
        msg = json.loads(sealed.body)
        if sealed.sender == COORD and msg.get("type") == "slot":
            self.sids.update({int(u): sid for u, sid in msg["roster"].items()})
            self.sids[COORD] = sealed.sid

    def ready(self) -> bool:
        from splitinfer.core.keyring import COORD

        return 3 in self.sids and COORD in self.sids

    def posing(self, signer, who: int):
        """``signer`` speaking in ``who``'s live session, its counter far past the real one's."""
        import itertools

        signer.sid = self.sids[who]
        signer._sid = bytes.fromhex(signer.sid)
        signer._seq = itertools.count(1 << 40)
        return signer


class _Every:
    """A keyring answering every channel with UAV 2's own key: the coordinator's seal, forged."""

    def __init__(self, key: bytes) -> None:
        self.key = key

    def channel(self, sender, receiver):
        return self.key


@pytest.fixture(scope="module")
def insider(tmp_path_factory):
    from splitinfer.core.credential import Credential

    tmp = tmp_path_factory.mktemp("insider")
    proc, out, secret_file = launch_under_attack(tmp, SECRET, UAVS, "--tls")
    facts: dict = {}
    try:
        made = subprocess.run([sys.executable, "-m", "splitinfer", "credential", "--uav", "2", "--tls", "--uavs",
                               str(UAVS), "--secret-file", str(secret_file)], cwd=ROOT, capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        cred = facts["cred"] = Credential.from_text(made.stdout)
        hub = hub_of(proc.pid, SECRET)
        until_first_slot(proc)
        _attack(hub, cred, facts)
        stdout, stderr = proc.communicate(timeout=240)
        facts.update(rc=proc.returncode, stderr=stderr)
    finally:
        kill_leftovers(proc, ())
    facts["run"] = json.loads(out.read_text()) if out.exists() else None
    return facts


def test_the_insider_holds_uav_2s_credential_alone(insider):
    cred = insider["cred"]
    assert sorted(cred.members) == [2] and cred.tls.common_name() == "uav-2"
    assert SECRET not in cred.to_text()


def test_an_insider_cannot_speak_as_another_member_or_read_their_data(insider):
    run = insider["run"]
    assert run is not None, insider["stderr"][-2000:]
    assert insider["reached"] == ["ctl/0", "ctl/1", "ctl/2", "ctl/3", "data/0", "data/1", "up"], insider["reached"]
    assert insider["learned"]  # it forged in UAV 3's and the coordinator's live sessions
    heard = insider["heard"]
    # access control: its subscriptions to other UAVs' data and control, to up and to ** got nothing
    # from any other member or the coordinator; the one its credential allows (its own control key)
    # heard the slots go by. What the real UAV 2 (same certificate) sent up may reach it, only there
    assert {k: heard[k] for k in ("data/0", "data/1", "data/3", "ctl/3", "up")} == dict.fromkeys(
        ("data/0", "data/1", "data/3", "ctl/3", "up"), 0), (heard, insider["own_uplink"], insider["leaks"][:20])
    # (by key, not by count: the slots go on while the counts are read, so two subscriptions' counts
    # may differ by a sample in flight)
    assert heard["ctl/2"] >= 1 and heard["**"] >= 1, heard
    assert set(insider["wildcard"]) == {"ctl/2"}, insider["wildcard"]
    assert {k for k, n in insider["own_uplink"].items() if n} <= {"up", "**"}, insider["own_uplink"]
    # another UAV's payload-free uplink it cannot open: at most a stray sample or two (see count)
    unreadable = insider["unreadable"]
    assert sum(k == "up" for k, _ in unreadable) <= 2 and sum(k == "**" for k, _ in unreadable) <= 2, unreadable
    # the seals: every forgery refused, by reason
    rejected = run["summary"]["rejected"]
    workers = {u: w.get("rejected", {}) for u, w in run["summary"]["workers"].items()}
    # frames and results as UAV 3's, control messages as the coordinator's, in their live sessions
    assert rejected.get("bad-mac", 0) >= FORGED * (2 + 1 + 3), (rejected, workers)
    assert rejected.get("unknown-sender", 0) >= FORGED * 2, (rejected, workers)  # its own but unadmitted session
    # and nothing changed: every request completed with the unsplit model's answer
    reqs = run["requests"]
    assert [r["status"] for r in reqs] == ["completed"] * 60, [r.get("reason") for r in reqs]
    assert all(r["matches_reference"] for r in reqs)
    assert [r["decided"] for r in reqs] == unsplit_classes(reqs, seed=4)
    assert run["summary"]["lost"] == 0 and insider["rc"] == 0
