"""Who may speak on the swarm: every attachment is sealed by its sender for its one receiver.

A sealed attachment is ``tag | head | ciphertext``. ``head`` is fixed binary in the clear (magic
and version, the sender's UAV id (:data:`COORD` for the coordinator), the sender's session id,
its sequence number, the run id, the body's length): what the receiver needs to find the key.
The seal is AES-256-GCM (NIST SP 800-38D) used as an AEAD the standard way:

- the key is the sender's session key on the channel between sender and receiver
  (:func:`splitinfer.core.keyring.session_key`: K_i between UAV i and the coordinator, K_ij
  between UAVs i and j), so only the two ends of a channel can seal or open what crosses it;
- the nonce is the session's counter (96 bits: four zero bytes, then the 64-bit sequence), never
  used twice under one key (one counter per session, one key per session);
- the plaintext is ``head + body`` (``body`` is the frame header or the message JSON): the
  message and the header are encrypted, and the opened head must equal the clear one, which
  binds the run and the body's length;
- the associated data is the sample's payload (activation bytes, an image, logits): it is
  authenticated, not encrypted (``--tls`` encrypts the links), and GCM's tag covers every byte of
  it without the payload being copied into one buffer with the head.

Nothing in a sample (head, header, route, activation bytes, logits) can be changed or made up
without the channel's key; a sample opened under another sender's key does not verify. A head
that comes again is a replay and refused.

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

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM

from splitinfer.core.keyring import COORD, as_keyring, session_key

MAGIC = b"SI4"  # SI1: HMAC-SHA256 tags, SI2: Poly1305, SI3: GMAC under one swarm key (all refused, as "unsealed")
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
    """A key for one purpose (the Zenoh link password) from the swarm secret."""
    return hmac.new(secret, f"splitinfer/{purpose}/v1".encode(), hashlib.sha256).digest()


def _run_bytes(run: str | None) -> bytes:
    raw = (run or "").encode()
    if len(raw) > 16:
        raise ValueError(f"run id {run!r} is longer than 16 bytes")
    return raw.ljust(16, b"\0")


def _nonce(seq: int) -> bytes:
    return seq.to_bytes(12, "big")


def _aead(keyring, sender: int, receiver: int, sid: bytes) -> AESGCM | None:
    channel = keyring.channel(sender, receiver)
    return None if channel is None else AESGCM(session_key(channel, sender, sid))


class Signer:
    """Seals what one sender puts on the wire: its id, a fresh session id, a counter.

    ``keys``: the sender's keyring (:mod:`splitinfer.core.keyring`), or the master secret."""

    def __init__(self, keys, sender: int, run: str | None = None) -> None:
        self.keys = as_keyring(keys)
        self.sender = sender
        self.sid = os.urandom(8).hex()
        self._sid = bytes.fromhex(self.sid)
        self.run = run
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._aeads: dict[int, AESGCM] = {}  # receiver -> this session's cipher on that channel

    def seal(self, body: bytes, payload=b"", to: int = COORD) -> bytes:
        """The attachment for ``body`` and ``payload``, for receiver ``to`` alone."""
        aead = self._aeads.get(to)
        if aead is None:
            aead = _aead(self.keys, self.sender, to, self._sid)
            if aead is None:
                raise ValueError(f"sender {self.sender} holds no key for receiver {to}")
            self._aeads[to] = aead
        with self._lock:
            seq = next(self._seq)
        head = _HEAD.pack(MAGIC, self.sender, self._sid, seq, _run_bytes(self.run), len(body))
        sealed = aead.encrypt(_nonce(seq), head + body, payload if len(payload) else None)
        return sealed[-TAG_BYTES:] + head + sealed[:-TAG_BYTES]


@dataclass(frozen=True)
class Sealed:
    sender: int
    sid: str
    seq: int
    run: str
    body: bytes


class _Window:
    """One (sender, session): its cipher, and the last :data:`WINDOW` sequence numbers seen."""

    def __init__(self, aead: AESGCM) -> None:
        self.aead = aead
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
    """Checks seals for one receiver: key, run, replay; counts what it rejects.

    ``keys``: the receiver's keyring (or the master secret); ``me``: the receiver's id
    (:data:`COORD` for the coordinator). ``run`` is the run this process takes part in (None
    until it knows: then any run is accepted and :meth:`open` reports the one it carried).
    ``roster`` maps each sender the process accepts to its live session id.
    """

    #: most (sender, session) windows kept: a flood of fresh sessions cannot grow memory
    MAX_WINDOWS = 1024

    def __init__(self, keys, rejections: Rejections | None = None, run: str | None = None,
                 me: int = COORD) -> None:
        self.keys = as_keyring(keys)
        self.me = me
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
        start = TAG_BYTES + _HEAD.size
        if len(attachment) < start or attachment[TAG_BYTES:TAG_BYTES + 3] != MAGIC:
            raise Rejected("unsealed", "no seal on the attachment")
        head = attachment[TAG_BYTES:start]
        _magic, sender, sid, seq, run, n = _HEAD.unpack(head)
        if len(attachment) != start + _HEAD.size + n:
            raise Rejected("unsealed", "body length does not match the seal")
        key = (sender, sid.hex())
        with self._lock:
            window = self._windows.get(key)
        aead = window.aead if window is not None else _aead(self.keys, sender, self.me, sid)
        if aead is None:
            raise Rejected("unknown-sender", f"no key for sender {sender}")
        try:
            opened = aead.decrypt(_nonce(seq), attachment[start:] + attachment[:TAG_BYTES],
                                  payload if len(payload) else None)
        except InvalidTag:
            raise Rejected("bad-mac", f"seal does not verify (claims sender {sender})") from None
        if opened[:_HEAD.size] != head:
            raise Rejected("bad-mac", "the sealed head is not the clear one")
        run_id = run.rstrip(b"\0").decode(errors="replace")
        if self.run is not None and run_id != self.run:
            raise Rejected("other-run", f"run {run_id!r}, this is {self.run!r}")
        with self._lock:
            window = self._windows.get(key)
            if window is None:
                if len(self._windows) >= self.MAX_WINDOWS:
                    live = {(s, i) for s, i in self.roster.items()}
                    for k in [k for k in self._windows if k not in live][: len(self._windows) // 2]:
                        del self._windows[k]
                window = self._windows[key] = _Window(aead)
            if not window.admit(seq):
                raise Rejected("replay", f"sequence {seq} from sender {sender} seen before")
        return Sealed(sender, key[1], seq, run_id, opened[_HEAD.size:])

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
