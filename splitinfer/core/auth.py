"""Who may speak on the swarm: every attachment is sealed with a MAC and checked on arrival.

A sealed attachment is ``tag | head | body``: ``head`` is fixed binary (magic and version, the
sender's UAV id (:data:`COORD` for the coordinator), the sender's session id, its sequence
number, the run id, the body's length), ``body`` the frame header or message JSON. ``tag`` is a
GMAC tag (AES-256-GCM with the payload as its only authenticated data, NIST SP 800-38D) over the
sample's payload under a one-time key that HMAC-SHA256 derives from the swarm's frame key and
``head + body``: nothing in a frame or message (header, route, activation bytes, logits) can be
changed or made up without the secret (another head or body gives another key; another payload
a GMAC forgery). A head is never sealed twice (a random session id per signer, a counter per
session), so no one-time key is used twice and GCM's fixed nonce is safe; a head that comes
again is a replay and refused. Seal and verify each pass over every byte of an activation: GMAC
(AES-NI and carry-less multiply) took 0.14 ms for 1.6 MB of memory not in cache here, against
0.37 ms for the Poly1305 tag this replaced and 0.65 ms per MB for HMAC-SHA256.

Against replay, each receiver keeps a window of sequence numbers per (sender, session): a
sample seen before, or older than the window, is rejected; samples of another run are rejected.
Which session id is the live one for each UAV is the roster's business (the coordinator learns
it from the worker's hello and tells every worker), see :meth:`Verifier.known`.

Every rejection is counted by reason (:class:`Rejections`), never raised out of a receive loop.
"""
from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import struct
import threading
from collections import Counter
from dataclasses import dataclass

from cryptography.hazmat.primitives.ciphers.aead import AESGCM

#: The coordinator's sender id (UAVs are 0 .. N-1).
COORD = -1
MAGIC = b"SI3"  # SI1: HMAC-SHA256 tags, SI2: Poly1305 (both refused now, as "unsealed")
TAG_BYTES = 16
_HEAD = struct.Struct("<3si8sQ16sI")  # magic, sender, session id, sequence, run id, body length
#: How far behind the newest sequence number a sender's sample may arrive (threads reorder).
WINDOW = 4096


class Rejected(ValueError):
    """A sample that is not accepted; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class Rejections:
    """Rejected samples per reason, shared by a process's receive loops."""

    def __init__(self) -> None:
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def count(self, reason: str) -> None:
        with self._lock:
            self._counts[reason] += 1

    def to_json(self) -> dict[str, int]:
        with self._lock:
            return dict(sorted(self._counts.items()))

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


def derive(secret: bytes, purpose: str) -> bytes:
    """A key for one purpose (frame MACs, the Zenoh password) from the swarm secret."""
    return hmac.new(secret, f"splitinfer/{purpose}/v1".encode(), hashlib.sha256).digest()


def _run_bytes(run: str | None) -> bytes:
    raw = (run or "").encode()
    if len(raw) > 16:
        raise ValueError(f"run id {run!r} is longer than 16 bytes")
    return raw.ljust(16, b"\0")


#: GCM's nonce: every key is used once (see the module's docstring), so it may be fixed
_NONCE = bytes(12)


def _tag(key: bytes, head: bytes, body: bytes, payload) -> bytes:
    """GMAC over the payload under the one-time key HMAC(key, head + body); ``head`` fixes the
    body's length, so the parts cannot be re-cut."""
    return AESGCM(hmac.digest(key, head + body, "sha256")).encrypt(_NONCE, b"", payload if len(payload) else None)


class Signer:
    """Seals what one sender puts on the wire: its id, a fresh session id, a counter."""

    def __init__(self, secret: bytes, sender: int, run: str | None = None) -> None:
        self.key = derive(secret, "frames")
        self.sender = sender
        self.sid = os.urandom(8).hex()
        self._sid = bytes.fromhex(self.sid)
        self.run = run
        self._seq = itertools.count(1)
        self._lock = threading.Lock()

    def seal(self, body: bytes, payload=b"") -> bytes:
        with self._lock:
            seq = next(self._seq)
        head = _HEAD.pack(MAGIC, self.sender, self._sid, seq, _run_bytes(self.run), len(body))
        return _tag(self.key, head, body, payload) + head + body


@dataclass(frozen=True)
class Sealed:
    sender: int
    sid: str
    seq: int
    run: str
    body: bytes


class _Window:
    """Sequence numbers seen from one (sender, session), the last :data:`WINDOW` of them."""

    def __init__(self) -> None:
        self.top = 0
        self.seen: set[int] = set()

    def admit(self, seq: int) -> bool:
        if seq <= self.top - WINDOW or seq in self.seen:
            return False
        self.seen.add(seq)
        if seq > self.top:
            self.top = seq
            if len(self.seen) > 2 * WINDOW:
                self.seen = {s for s in self.seen if s > self.top - WINDOW}
        return True


class Verifier:
    """Checks seals for one receiving process: MAC, run, replay; counts what it rejects.

    ``run`` is the run this process takes part in (None until it knows: then only the run
    field's MAC is checked and :meth:`open` reports the run it carried). ``roster`` maps each
    sender the process accepts to its live session id.
    """

    #: most (sender, session) windows kept: a flood of fresh sessions cannot grow memory
    MAX_WINDOWS = 1024

    def __init__(self, secret: bytes, rejections: Rejections | None = None, run: str | None = None) -> None:
        self.key = derive(secret, "frames")
        self.rejections = rejections or Rejections()
        self.run = run
        self.roster: dict[int, str] = {}
        self._windows: dict[tuple[int, str], _Window] = {}
        self._admitted: set[tuple[int, str]] = set()  # (sender, session) pairs known() accepted
        self._lock = threading.Lock()

    def open(self, attachment: bytes, payload=b"") -> Sealed:
        """The sealed sample's content, or :class:`Rejected` (already counted)."""
        try:
            return self._open(attachment, payload)
        except Rejected as exc:
            self.rejections.count(exc.reason)
            raise

    def _open(self, attachment: bytes, payload) -> Sealed:
        attachment = attachment if isinstance(attachment, bytes) else bytes(attachment or b"")
        if len(attachment) < TAG_BYTES + _HEAD.size or attachment[TAG_BYTES:TAG_BYTES + 3] != MAGIC:
            raise Rejected("unsealed", "no seal on the attachment")
        tag = attachment[:TAG_BYTES]
        head = attachment[TAG_BYTES:TAG_BYTES + _HEAD.size]
        body = attachment[TAG_BYTES + _HEAD.size:]
        _magic, sender, sid, seq, run, n = _HEAD.unpack(head)
        if n != len(body):
            raise Rejected("unsealed", "body length does not match the seal")
        if not hmac.compare_digest(tag, _tag(self.key, head, body, payload)):
            raise Rejected("bad-mac", f"seal does not verify (claims sender {sender})")
        run_id = run.rstrip(b"\0").decode(errors="replace")
        if self.run is not None and run_id != self.run:
            raise Rejected("other-run", f"run {run_id!r}, this is {self.run!r}")
        sealed = Sealed(sender, sid.hex(), seq, run_id, body)
        with self._lock:
            key = (sender, sealed.sid)
            window = self._windows.get(key)
            if window is None:
                if len(self._windows) >= self.MAX_WINDOWS:
                    live = {(s, i) for s, i in self.roster.items()}
                    for k in [k for k in self._windows if k not in live][: len(self._windows) // 2]:
                        del self._windows[k]
                window = self._windows[key] = _Window()
            if not window.admit(seq):
                raise Rejected("replay", f"sequence {seq} from sender {sender} seen before")
        return sealed

    def known(self, sealed: Sealed) -> bool:
        """Whether the sample comes from a roster member's live session (counted if not).

        A session this process once accepted and the roster has dropped since (a UAV declared
        lost, a frozen one that thawed before its fresh hello) is counted as ``former-member``:
        its late frames are refused like any other, but they are not an outsider's.
        """
        pair = (sealed.sender, sealed.sid)
        ok = self.roster.get(sealed.sender) == sealed.sid
        with self._lock:
            if ok:
                if len(self._admitted) < self.MAX_WINDOWS:
                    self._admitted.add(pair)
            else:
                self.rejections.count("former-member" if pair in self._admitted else "unknown-sender")
        return ok

    def reject(self, reason: str) -> None:
        """Count a rejection decided after the seal (schema, bounds, wrong destination ...)."""
        self.rejections.count(reason)
