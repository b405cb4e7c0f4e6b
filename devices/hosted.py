"""One UAV of a worker process on the process's Zenoh session: :class:`HostedUav`.

It holds the UAV's :class:`devices.uav.Uav` (compute and radio threads, queues, counters,
memory budget), its transport, signer, verifier and rejection counters, its control and data
subscribers and its liveliness token. It is throttled, paced, counted and fails on its own: a
``stop`` makes only this UAV leave (its token goes, its ``bye`` carries its counters); a frame
two UAVs of one process exchange still crosses Zenoh and is paced by the sender's radio.

Every sample is opened with this UAV's own keys (:class:`~splitinfer.core.auth.Verifier` over a
:class:`~splitinfer.core.keyring.MemberKeys`: its K_i from the worker's credential, and the pair
keys the coordinator's ``keys`` message hands it) and checked against its message schema; the
coordinator may send control messages, peers only acks and frames, and only from the session the
roster names. Nothing a sample holds can end a loop.
``configure`` and ``stop`` are handled here (they concern the session: the roster, the peers'
publishers, leaving); every other control message goes to :meth:`devices.uav.Uav.on_ctl`, every
activation chunk to :meth:`devices.uav.Uav.on_chunk`.
"""
from __future__ import annotations

import os
import sys
import threading
import time

from devices.workerconf import UavSpec, WorkerConfig
from splitinfer.core.auth import Rejected, Rejections, Signer, Verifier
from splitinfer.core.config.kinds import resolve_kind
from splitinfer.core.keyring import COORD, KEY_BYTES, MemberKeys
from splitinfer.core.keys import key_alive, key_ctl, key_data
from splitinfer.core.messages import check_msg, decode_msg, encode_msg
from splitinfer.core.wire import WireError

#: control messages each kind of sender may send a worker
FROM_COORD = ("keys", "configure", "slot", "capture", "stop", "reroute", "locate", "ping", "dilation", "go")
FROM_PEER = ("ack", "warm")


def uav_logger(uav_id: int):
    def log(msg: str) -> None:
        print(f"[uav {uav_id}] {msg}", file=sys.stderr, flush=True)
    return log


class HostedUav:
    """One UAV of the group: its Uav, transport, seals, subscribers, token and receive threads."""

    def __init__(self, session, conf: WorkerConfig, spec: UavSpec, transport_cls=None, pool=None) -> None:
        import zenoh

        from devices.transport import CTL_FIFO, ZenohTransport
        from devices.uav import Uav

        self.spec = spec
        self.uid = spec.uav_id
        self.log = uav_logger(spec.uav_id)
        self.kind = resolve_kind(spec.device)
        self.rejections = Rejections()
        self.keys = MemberKeys(spec.uav_id, conf.credential.members[spec.uav_id])
        self.signer = Signer(self.keys, spec.uav_id)
        self.verifier = Verifier(self.keys, self.rejections, me=spec.uav_id)
        self.transport = (transport_cls or ZenohTransport)(session, conf.swarm, spec.uav_id, self.signer, pool)
        self.uav = Uav(spec.uav_id, self.kind, self.transport, spec.memory_bytes, self.log, self.rejections)
        self.ctl_sub = session.declare_subscriber(key_ctl(conf.swarm, spec.uav_id),
                                                  zenoh.handlers.FifoChannel(CTL_FIFO))
        # activation chunks are opened, checked and reassembled in Zenoh's own receiving thread
        # (a callback): a FIFO and a thread of ours to drain it cost one more wake-up per hop
        # (0.1-0.5 ms on 2 cores); a slow callback holds Zenoh's reader, so BLOCK back-pressure
        # still reaches the sender
        self.data_sub = session.declare_subscriber(key_data(conf.swarm, spec.uav_id), self._on_data)
        self.token = session.liveliness().declare_token(key_alive(conf.swarm, spec.uav_id))
        self.leave_requested = threading.Event()
        self.why = ""
        self.left = False
        self.joined_at = time.monotonic()
        self.first_slot: float | None = None

    # --- life cycle ----------------------------------------------------------------------------

    def start(self) -> None:
        threading.Thread(target=self._ctl_loop, name=f"uav{self.uid}-ctl", daemon=True).start()
        self.uav.start()

    def joined(self, run: str) -> None:
        self.verifier.run = self.signer.run = run

    def hello(self, conf: WorkerConfig) -> None:
        self.joined_at = time.monotonic()
        self.log(f"joined swarm {conf.swarm!r}: coordinator at {', '.join(conf.connect)}, run {self.verifier.run}, "
                 f"as UAV {self.uid} ({self.kind.name}), "
                 + (f"listening on {', '.join(conf.listen)}" if conf.listen else "through the hub alone"))
        self.transport.send_up(encode_msg("hello", uav=self.uid, device=self.kind.name, pid=os.getpid(),
                                          host=os.uname().nodename, memory_bytes=self.uav.memory_bytes,
                                          mults_per_s=self.kind.mults_per_s))

    def request_leave(self, reason: str) -> None:
        if not self.leave_requested.is_set():
            self.why = reason
            self.leave_requested.set()

    def leave(self, verbose: bool, coordinator_here: bool) -> None:
        """Stop this UAV alone: its threads end, its counters go up in a ``bye``, its token goes."""
        if self.left:
            return
        self.left = True
        if verbose:
            self.log(f"stopping: {self.why or '?'}")
        self.uav.stop()
        self.uav.join(2.0)
        try:
            if self.transport.up.matching and coordinator_here:
                self.transport.send_up(encode_msg("bye", uav=self.uid, reason=self.why,
                                                  stats={**self.uav.stats(), "rejected": self.rejections.to_json()}))
        finally:
            self.token.undeclare()  # its subscribers stay until the session closes; they ignore everything

    # --- receiving -----------------------------------------------------------------------------

    def _opened(self, sample, allowed_coord, allowed_peer):
        """(sender, message, payload) of a sample we accept, else None (counted)."""
        verifier = self.verifier
        att = sample.attachment.to_bytes() if sample.attachment else b""
        payload = sample.payload.to_bytes()
        try:
            sealed = verifier.open(att, payload)
        except Rejected:
            return None
        if sealed.sender == COORD:
            if verifier.roster.setdefault(COORD, sealed.sid) != sealed.sid:
                verifier.reject("unknown-sender")
                return None
            allowed = allowed_coord
        else:
            if not verifier.known(sealed):
                return None
            allowed = allowed_peer
        return sealed, allowed, payload

    def _handle_ctl(self, sealed, allowed, payload) -> None:
        uav, transport, verifier, uid = self.uav, self.transport, self.verifier, self.uid
        msg = None
        try:
            msg = check_msg(decode_msg(sealed.body), allowed)
            if msg["type"] == "keys":
                self._learn_keys(msg)
            elif msg["type"] == "configure":
                try:
                    uav.configure(msg)
                except Exception as exc:  # e.g. a weights file missing on this host: say so now
                    transport.send_up(encode_msg("configured", uav=uid, ok=False, pid=os.getpid(),
                                                 reason=f"UAV {uid} could not load its net: {exc}"))
                    return
                roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                verifier.roster.update(roster)
                missing = transport.connect_peers(msg.get("peers", list(roster)), float(msg.get("match_timeout_s", 20)),
                                                  wait_for=list(roster))
                if missing:
                    self.log(f"no subscriber matched on {missing} within {msg.get('match_timeout_s', 20)} s")
                if msg.get("warm"):
                    transport.warm(roster)
                transport.send_up(encode_msg("configured", uav=uid, ok=not missing, unmatched=missing,
                                             pid=os.getpid()))
            elif msg["type"] == "stop":
                self.request_leave("stop message")
            else:
                if msg["type"] == "slot":
                    if self.first_slot is None:
                        self.first_slot = time.monotonic()
                        self.log(f"first slot (slot {msg.get('slot')}) {self.first_slot - self.joined_at:.1f} s after "
                                 f"joining, cell {msg.get('positions', {}).get(str(uid), '?')}, "
                                 f"layers {sorted(msg.get('hold', []))}")
                    roster = {int(u): str(sid) for u, sid in msg["roster"].items()}
                    verifier.roster = {COORD: verifier.roster.get(COORD), **roster}
                    transport.connect_peers(list(roster), 2.0)
                uav.on_ctl(msg, payload)
        except (WireError, ValueError, KeyError, TypeError) as exc:
            verifier.reject("schema")
            self.log(f"bad control message: {exc}")
            if msg and isinstance(msg.get("request"), int):  # fail its request now, not at timeout
                transport.send_up(encode_msg("failed", run=verifier.run, request=msg["request"], uav=uid,
                                             reason=f"UAV {uid} rejected a {msg.get('type')} message: {exc}"))
        except Exception as exc:  # report, keep serving
            import traceback

            self.log(traceback.format_exc())
            transport.send_up(encode_msg("error", uav=uid, reason=f"{type(exc).__name__}: {exc}"))

    def _learn_keys(self, msg: dict) -> None:
        """The pair keys the coordinator derived for this UAV (``keys``, sealed under its K_i)."""
        pairs = {int(j): bytes.fromhex(k) for j, k in msg["pairs"].items()}
        if msg["uav"] != self.uid or any(len(k) != KEY_BYTES for k in pairs.values()):
            raise WireError(f"keys for UAV {msg['uav']}, or of the wrong size")
        self.keys.learn(pairs)

    def _ctl_loop(self) -> None:
        import zenoh

        while True:
            try:
                sample = self.ctl_sub.recv()
            except zenoh.ZError:
                return  # session closed
            if self.left:
                continue
            try:
                got = self._opened(sample, FROM_COORD, FROM_PEER)
                if got is not None:
                    self._handle_ctl(*got)
            except Exception as exc:  # nothing from the wire ends this loop
                self.log(f"control sample dropped: {type(exc).__name__}: {exc}")

    def _on_data(self, sample) -> None:
        """One activation chunk, in Zenoh's receiving thread; nothing in it may raise."""
        if self.left:
            return
        try:
            got = self._opened(sample, (), ())
            if got is not None:
                sealed, _allowed, payload = got
                if sealed.sender == COORD:
                    self.verifier.reject("unexpected")
                    return
                self.uav.on_chunk(sealed.body, payload, sealed.sender)
        except Exception as exc:
            self.verifier.reject("malformed")
            self.log(f"data sample dropped: {type(exc).__name__}: {exc}")
