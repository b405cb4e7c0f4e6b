"""Who holds which key: the key schedule of a swarm and the keyrings of its members.

Every key comes from the coordinator's master secret by HKDF-SHA256 (RFC 5869):

- ``member_key(master, i)``, K_i: UAV i's enrolment key, what its worker is given (in its
  environment, or in a credential file an operator made with ``splitinfer credential``); it
  seals what passes between UAV i and the coordinator, both ways;
- ``pair_key(master, i, j)``, K_ij = K_ji: what UAVs i and j seal their frames and acks to each
  other with; the coordinator derives them and hands each UAV its own (the ``keys`` message,
  sealed and encrypted under K_i), so no third member holds them;
- the seal key of one sender's session on one of these channel keys (:func:`session_key`),
  which :mod:`splitinfer.core.auth` uses with the session's counter as GCM's nonce.

A :class:`MasterKeys` (the coordinator's) derives any channel key; a :class:`MemberKeys` (one
UAV's) holds K_i and the pair keys it was handed, and so reaches exactly the channels that
UAV i is one end of. ``channel(sender, receiver)`` is the channel key, or None where the holder
has none: a member cannot seal, nor open, a sample between two others.
"""
from __future__ import annotations

import threading

from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.kdf.hkdf import HKDF, HKDFExpand

#: The coordinator's sender id (UAVs are 0 .. N-1).
COORD = -1
KEY_BYTES = 32
_SALT = b"splitinfer/master/v1"


def _hkdf(master: bytes, info: str) -> bytes:
    return HKDF(hashes.SHA256(), KEY_BYTES, _SALT, info.encode()).derive(master)


def member_key(master: bytes, uav: int) -> bytes:
    """K_i: UAV ``uav``'s enrolment key."""
    return _hkdf(master, f"splitinfer/member/{int(uav)}/v1")


def pair_key(master: bytes, a: int, b: int) -> bytes:
    """K_ab = K_ba: the key UAVs ``a`` and ``b`` seal what they send each other with."""
    lo, hi = sorted((int(a), int(b)))
    if lo == hi:
        raise ValueError("a pair key joins two different UAVs")
    return _hkdf(master, f"splitinfer/pair/{lo}/{hi}/v1")


def session_key(channel: bytes, sender: int, sid: bytes) -> bytes:
    """The seal key of ``sender``'s session ``sid`` on ``channel``: each session (a random id per
    signer) gets keys of its own, so its counter may start at 1 without a nonce coming twice."""
    info = b"splitinfer/seal/v4/" + int(sender).to_bytes(4, "little", signed=True) + bytes(sid)
    return HKDFExpand(hashes.SHA256(), KEY_BYTES, info).derive(channel)


class MasterKeys:
    """The coordinator's keyring: every channel key, derived from the master on first use.

    ``members``: how many UAVs the swarm has (ids beyond it have no key); None for any id."""

    #: most derived keys kept (each further one is derived again when needed)
    MAX_CACHED = 4096

    def __init__(self, master: bytes, members: int | None = None) -> None:
        self._master = bytes(master)
        self.members = members
        self._cache: dict[tuple[int, ...], bytes] = {}  # (i,): K_i; (i, j): K_ij
        self._lock = threading.Lock()

    def _ok(self, uav: int) -> bool:
        return uav >= 0 and (self.members is None or uav < self.members)

    def channel(self, sender: int, receiver: int) -> bytes | None:
        if sender == receiver:
            return None
        if COORD in (sender, receiver):  # UAV i and the coordinator: K_i
            uavs = (receiver if sender == COORD else sender,)
        else:  # two UAVs: K_ij
            uavs = tuple(sorted((sender, receiver)))
        if not all(self._ok(u) for u in uavs):
            return None
        with self._lock:
            key = self._cache.get(uavs)
        if key is None:
            key = member_key(self._master, uavs[0]) if len(uavs) == 1 else pair_key(self._master, *uavs)
            with self._lock:
                if len(self._cache) < self.MAX_CACHED:
                    self._cache[uavs] = key
        return key

    def pairs_of(self, uav: int) -> dict[int, bytes]:
        """Every pair key of UAV ``uav`` in a swarm of ``members`` UAVs (what its ``keys`` message carries)."""
        if self.members is None:
            raise ValueError("pairs_of needs the swarm's size")
        return {j: self.channel(uav, j) for j in range(self.members) if j != uav}


class MemberKeys:
    """One UAV's keyring: its K_i and the pair keys the coordinator handed it (:meth:`learn`)."""

    def __init__(self, uav: int, key: bytes, pairs: dict[int, bytes] | None = None) -> None:
        self.uav = int(uav)
        self.key = bytes(key)
        self._pairs: dict[int, bytes] = dict(pairs or {})

    def learn(self, pairs: dict[int, bytes]) -> None:
        self._pairs.update({int(j): bytes(k) for j, k in pairs.items() if int(j) != self.uav})

    def channel(self, sender: int, receiver: int) -> bytes | None:
        if sender == self.uav:
            other = receiver
        elif receiver == self.uav:
            other = sender
        else:
            return None  # a channel between two others
        if other == self.uav:
            return None
        return self.key if other == COORD else self._pairs.get(other)


def as_keyring(keys):
    """A keyring as given, or the master secret's (bytes)."""
    if isinstance(keys, (bytes, bytearray)):
        return MasterKeys(bytes(keys))
    return keys
