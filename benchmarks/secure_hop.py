"""What members' own seals and ``--tls`` cost per hop.

Two rungs, each side by side in one run, medians:

- **seals**: one frame's seal at the sender plus its verification at the receiver, in-process,
  per payload size: the previous construction (a GMAC tag, AES-256-GCM with the payload as its
  only authenticated data and a fixed nonce, under a one-time key HMAC-SHA256(swarm key, head +
  body)), kept here as the reference, against the per-member seal of
  :mod:`splitinfer.core.auth` (AES-256-GCM under the sender's session key on the channel to its
  receiver, the counter as nonce, head + body encrypted, the payload authenticated). The two
  alternate within every repeat, over the same payload and header, so both meet the same caches.
- **TLS**: a plain Zenoh put from this process to an echo process that answers each sample with
  the wall-clock time it arrived (one host, one clock), shared memory off (every byte on a
  link, as between hosts): over ``tcp`` with the swarm's link password, and over ``tls`` with
  mutual TLS and the swarm's access-control rules, each end with a certificate of the swarm's CA
  (the bench as UAV 0, the echo as UAV 1, on the swarm's own data and control keys). The two
  alternate in blocks; the added time per hop is tls's one-way median minus tcp's.

    python -m benchmarks.secure_hop                      # about 30 s here
    python -m benchmarks.secure_hop --repeats 50 --sizes 4700,1600000 --no-write

Rows go to the ``secure_hop`` section of RESULTS.md. Not a test: the times depend on the host.
"""
from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

from benchmarks._echo import medians_by_size, stop_echo

ROOT = Path(__file__).resolve().parents[1]
SECRET = b"secure-hop-benchmark-secret-0123456789"
#: LeNet's frames, AlexNet's activations and input, a VGG16-sized activation
SIZES = (4_700, 130_000, 600_000, 1_605_632)
REPLY_TIMEOUT_S = 5.0
SWARM = "bench"

ECHO = r"""
import struct, sys, time, zenoh
from devices.zacl import login
from devices.zconf import open_session
from splitinfer.core.credential import ENV, Credential
import os
cred = Credential.from_text(os.environ[ENV])
with open_session([], [sys.argv[1]], lease_s=None, shared_memory=False, **login(cred, "bench")) as s:
    pong = s.declare_publisher("splitinfer/bench/ctl/0", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = s.declare_subscriber("splitinfer/bench/data/1", lambda sample: pong.put(struct.pack("d", time.time())))
    t0 = time.monotonic()
    while not pong.matching_status.matching and time.monotonic() - t0 < 20:
        time.sleep(0.01)
    print("ready", flush=True)
    sys.stdin.readline()
"""


class PreviousSeal:
    """The seal this tree used before per-member keys: GMAC under HMAC(key, head + body)."""

    HEAD = struct.Struct("<3si8sQ16sI")

    def __init__(self, secret: bytes) -> None:
        from cryptography.hazmat.primitives.ciphers.aead import AESGCM

        self.aesgcm = AESGCM
        self.key = hmac.new(secret, b"splitinfer/frames/v1", hashlib.sha256).digest()
        self.seq = 0

    def _tag(self, head: bytes, body: bytes, payload) -> bytes:
        one_time = hmac.digest(self.key, head + body, "sha256")
        return self.aesgcm(one_time).encrypt(bytes(12), b"", payload if len(payload) else None)

    def seal(self, body: bytes, payload) -> bytes:
        self.seq += 1
        head = self.HEAD.pack(b"SI3", 1, bytes(8), self.seq, bytes(16), len(body))
        return self._tag(head, body, payload) + head + body

    def verify(self, attachment: bytes, payload) -> None:
        tag, head = attachment[:16], attachment[16:16 + self.HEAD.size]
        if not hmac.compare_digest(tag, self._tag(head, attachment[16 + self.HEAD.size:], payload)):
            raise ValueError("bad tag")


def seals_s(nbytes: int, repeats: int) -> tuple[float, float]:
    """Medians of seal + verify for one frame of ``nbytes``: (previous, per-member)."""
    from splitinfer.core.auth import Signer, Verifier
    from splitinfer.core.keyring import MasterKeys, MemberKeys, member_key

    payload, body = os.urandom(nbytes), b"h" * 200
    old = PreviousSeal(SECRET)
    one = MemberKeys(1, member_key(SECRET, 1))
    one.learn(MasterKeys(SECRET, 3).pairs_of(1))
    two = MemberKeys(2, member_key(SECRET, 2))
    two.learn(MasterKeys(SECRET, 3).pairs_of(2))
    signer, verifier = Signer(one, 1, "bench"), Verifier(two, run="bench", me=2)
    before, after = [], []
    for i in range(repeats + 3):
        t0 = time.perf_counter()
        old.verify(old.seal(body, payload), payload)
        t1 = time.perf_counter()
        verifier.open(signer.seal(body, payload, 2), payload)
        t2 = time.perf_counter()
        if i >= 3:  # the first three: a warm-up
            before.append(t1 - t0)
            after.append(t2 - t1)
    return statistics.median(before), statistics.median(after)


def _login(way: str, uav: int) -> tuple[dict, dict]:
    """(open_session's authentication, the echo's environment) for ``way`` "tcp" or "tls"."""
    from devices.zacl import login
    from splitinfer.core.credential import child_env, issue
    from splitinfer.core.pki import Authority

    cred = issue(SECRET, [uav], Authority(SECRET) if way == "tls" else None, 2 if way == "tls" else None)
    return login(cred, SWARM), child_env(issue(SECRET, [1 - uav], Authority(SECRET) if way == "tls" else None,
                                               2 if way == "tls" else None))


def links_s(way: str, sizes: list[int], repeats: int) -> dict[int, tuple[float, float]]:
    """Per size: (one-way, round trip) medians of ``repeats`` puts over ``way`` ("tcp" or "tls")."""
    import zenoh

    from devices.zconf import free_tcp_port, open_session

    ep = f"{way}/127.0.0.1:{free_tcp_port()}"
    auth, echo_env = _login(way, 0)
    env = {**os.environ, **echo_env,
           "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    with open_session([ep], [], lease_s=None, shared_memory=False, **auth) as s:
        ping = s.declare_publisher(f"splitinfer/{SWARM}/data/1", congestion_control=zenoh.CongestionControl.BLOCK,
                                   express=True)
        pong = s.declare_subscriber(f"splitinfer/{SWARM}/ctl/0", zenoh.handlers.FifoChannel(8))
        echo = subprocess.Popen([sys.executable, "-c", ECHO, ep], stdout=subprocess.PIPE, stdin=subprocess.PIPE,
                                text=True, env=env, cwd=ROOT)
        try:
            return medians_by_size(ping, pong, echo, sizes, repeats, way, REPLY_TIMEOUT_S)
        finally:
            stop_echo(echo)


def _size(n: int) -> str:
    return f"{n / 1e6:.2g} MB" if n >= 1e6 else f"{n / 1e3:.3g} kB"


def _ms(s: float) -> str:
    return f"{s * 1e3:.3f}"


def main(argv: list[str] | None = None) -> int:
    from benchmarks._results import Measurement, table, update_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(str(s) for s in SIZES), help="payload sizes in bytes")
    ap.add_argument("--repeats", type=int, default=400, help="seals and puts per size (and way)")
    ap.add_argument("--rounds", type=int, default=4, help="tcp and tls blocks, in turn; their medians are pooled")
    ap.add_argument("--no-write", action="store_true", help="print the tables, leave RESULTS.md alone")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    m = Measurement()
    seal_rows = []
    for n in sizes:
        before, after = seals_s(n, a.repeats)
        seal_rows.append([_size(n), _ms(before), _ms(after), f"{(after - before) * 1e3:+.3f}"])
    ways: dict[str, list[dict]] = {"tcp": [], "tls": []}
    for _ in range(a.rounds):
        for way in ways:
            ways[way].append(links_s(way, sizes, a.repeats // a.rounds))
    rec = m.stop()

    def pooled(way: str, n: int, k: int) -> float:
        return statistics.median(r[n][k] for r in ways[way])

    link_rows = [[_size(n), _ms(pooled("tcp", n, 0)), _ms(pooled("tls", n, 0)),
                  f"{(pooled('tls', n, 0) - pooled('tcp', n, 0)) * 1e3:+.3f}",
                  _ms(pooled("tcp", n, 1)), _ms(pooled("tls", n, 1))] for n in sizes]
    text = (f"**Seals**: one frame's seal at the sender plus its verification at the receiver, in-process, "
            f"{a.repeats} of each after a warm-up, the two alternating over the same payload, medians. Previous: a "
            "GMAC tag under a one-time key HMAC-SHA256(swarm key, head + body), one key for the whole swarm. "
            "Per-member: AES-256-GCM under the sender's session key on its channel to the receiver, the counter "
            "as nonce, head and header encrypted, the payload authenticated (splitinfer/core/auth.py).\n\n"
            + table(["payload", "previous seal + verify (ms)", "per-member seal + verify (ms)", "added per hop (ms)"],
                    seal_rows)
            + f"\n\n**TLS**: a plain Zenoh put to an echo process on this host, shared memory off (every byte on a "
            f"link), {a.repeats // a.rounds} back to back per size after a warm-up in each of {a.rounds} rounds "
            "(tcp, then tls), medians pooled over the rounds. tcp: the swarm's link password. tls: mutual TLS "
            "with a certificate per end from the swarm's CA and the swarm's access-control rules in both sessions "
            "(`--tls`). Added per hop: tls minus tcp, one-way; the seals come on top, over either link.\n\n"
            + table(["payload", "tcp one-way (ms)", "tls one-way (ms)", "added per hop (ms)",
                     "tcp round trip (ms)", "tls round trip (ms)"], link_rows))
    print(text)
    if not a.no_write:
        update_section("secure_hop", text, measured=[rec])
    return 0


if __name__ == "__main__":
    sys.exit(main())
