"""Zenoh configuration for the swarm: peers, multicast scouting off, a hub endpoint, gossip.

Every session (coordinator and workers) is a peer. The coordinator listens on the hub endpoint;
each worker connects to the hub and listens itself (peers do not relay, so a worker that does
not listen cannot be reached by the others); gossip then builds the full mesh. No router and
no config file are needed. ``ZENOH_CONFIG`` style overrides are not read on purpose: the runtime
depends on these settings (the mesh a worker joins, the shared-memory threshold its hops are
timed with, the authentication every link needs).

With a swarm secret every session authenticates its links with Zenoh's user/password scheme
(user ``splitinfer``, a password derived from the secret, which every member's credential
carries): a session that lacks it cannot open a link to the hub or to any worker, so it can
neither publish nor subscribe. Under ``--tls`` every link is mutual TLS with the member's own
certificate instead, and every session holds the swarm's access-control rules
(:mod:`devices.zacl`). The link lease is short (``lease_s``) so a frozen peer is dropped, and
its liveliness token with it, within it.

Where members cannot all reach each other (UAVs that reach only the ground station), the swarm
is a star instead: one session in ``router`` mode (``splitinfer hub``, or the coordinator's own
with ``launch --router``) listens, and every other session is a ``client`` that connects to it
alone and listens nowhere; the router relays everything between them and checks the same
credentials on every link.
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
from typing import Sequence

ZENOH_USER = "splitinfer"
#: Default link lease: a frozen peer is noticed within about this long.
LEASE_S = 2.0
#: Payloads from this size on go through shared memory between processes of one host (Zenoh's
#: default is 3 kB). Smaller ones stay on the TCP link: LeNet's 4.7 and 12 kB frames took
#: 2.5-3 ms a hop through shared memory in a native 5-UAV swarm here and 0.85-1.0 ms over TCP,
#: while AlexNet's 16-37 kB frames were the same either way and 130 kB and more were faster
#: through shared memory (benchmarks/hop_overhead.py).
SHM_THRESHOLD = 65536
#: A ``warm`` message (and the first ``configure``) carries a payload this large, so it goes
#: through shared memory and a pair's first frame does not pay for mapping the sender's
#: segment (3-8 ms here) in the middle of a request.
WARM_BYTES = SHM_THRESHOLD


def zenoh_password(secret: bytes) -> str:
    from splitinfer.core.credential import link_password

    return link_password(secret)


def tls_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT`` as a TLS endpoint (``tls/HOST:PORT``); a TLS one as it is."""
    proto, sep, rest = endpoint.partition("/")
    return f"tls/{rest}" if sep and proto == "tcp" else endpoint


def _insert_tls(conf, tls, access) -> None:
    """Mutual TLS on every link with the member's certificate (inline, base64), and the swarm's
    access-control rules (:mod:`devices.zacl`), which name members by certificate."""
    import base64

    def b64(pem: str) -> str:
        return base64.b64encode(pem.encode()).decode()

    conf.insert_json5("transport/link/tls", json.dumps({
        "root_ca_certificate_base64": b64(tls.ca_pem),
        "listen_private_key_base64": b64(tls.key_pem), "listen_certificate_base64": b64(tls.cert_pem),
        "connect_private_key_base64": b64(tls.key_pem), "connect_certificate_base64": b64(tls.cert_pem),
        "enable_mtls": True,
        # the chain to the swarm's CA is checked on both ends; members are named by certificate,
        # not by the address their radio gives them
        "verify_name_on_connect": False}))
    if access is not None:
        conf.insert_json5("access_control", json.dumps(access))


#: Zenoh session modes: a mesh member, a star's centre, a star's member
MODES = ("peer", "router", "client")


def peer_config(listen: Sequence[str] = (), connect: Sequence[str] = (), shared_memory: bool = True,
                dictionary_file: str | None = None, password: str | None = None, lease_s: float | None = None,
                autoconnect: bool = True, tls=None, access: dict | None = None, mode: str = "peer"):
    """``shared_memory=False`` keeps every payload on the TCP link; otherwise Zenoh moves payloads
    of :data:`SHM_THRESHOLD` and more between processes of one host through /dev/shm, whatever
    the endpoint.

    Of two peers that learn of each other by gossip only the one with the greater id opens the
    link, and the hub (``autoconnect=False``) opens none: with user/password authentication,
    Zenoh 1.x rejects the second of two links opened at once in both directions
    (``Close(INVALID)``, eclipse-zenoh/zenoh#2577), which left workers unable to reach a peer.

    ``mode`` (:data:`MODES`): ``router`` relays between the clients connected to it, ``client``
    talks only through the router it connects to."""
    import zenoh

    if mode not in MODES:
        raise ValueError(f"Zenoh mode must be one of {MODES}, got {mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/gossip/autoconnect_strategy",
                      '{ peer: { to_router: "always", to_peer: "greater-zid" } }')
    if not autoconnect:
        conf.insert_json5("scouting/gossip/autoconnect", '{ peer: [] }')
    if not shared_memory:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    else:
        conf.insert_json5("transport/shared_memory/transport_optimization/message_size_threshold", str(SHM_THRESHOLD))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if password is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(ZENOH_USER))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if dictionary_file is not None:  # links that do not present these credentials are refused
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary_file))
    if tls is not None:
        _insert_tls(conf, tls, access)
    if lease_s is not None:
        conf.insert_json5("transport/link/tx/lease", str(max(100, int(lease_s * 1000))))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = (), secret: bytes | None = None,
                 lease_s: float | None = LEASE_S, shared_memory: bool = True, autoconnect: bool = True,
                 password: str | None = None, tls=None, access: dict | None = None, mode: str = "peer"):
    """A session (a peer unless ``mode`` says otherwise); with ``secret`` (the master: the password
    derived from it) or ``password`` (a member credential's), every link in and out is
    password-authenticated. With ``tls`` (a :class:`splitinfer.core.pki.TlsIdentity`) every link
    is mutual TLS instead, its endpoints ``tls/...``, and ``access``
    (:func:`devices.zacl.access_control`) limits each member.

    Zenoh reads the accepted passwords from a file: it exists, readable by this user only,
    for the duration of ``zenoh.open`` and is removed right after.
    """
    import zenoh

    if tls is not None:
        return zenoh.open(peer_config(listen, connect, shared_memory, lease_s=lease_s, autoconnect=autoconnect,
                                      tls=tls, access=access, mode=mode))
    if secret is not None:
        password = zenoh_password(secret)
    if password is None:
        return zenoh.open(peer_config(listen, connect, shared_memory, lease_s=lease_s, autoconnect=autoconnect,
                                      mode=mode))
    with tempfile.TemporaryDirectory(prefix="splitinfer-auth-") as tmp:
        path = os.path.join(tmp, "users")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with contextlib.closing(os.fdopen(fd, "w")) as fh:
            fh.write(f"{ZENOH_USER}:{password}\n")
        return zenoh.open(peer_config(listen, connect, shared_memory, path, password, lease_s, autoconnect,
                                      mode=mode))


def error_line(exc: BaseException) -> str:
    """Zenoh's message in one line, without the Rust source paths it appends."""
    import re

    text = " ".join(str(exc).split()) or type(exc).__name__
    if "Address already in use" in text:
        return "the address is already in use (another process listens there; pick another port)"
    return re.sub(r"\s*at \S+\.rs:\d+\.?", "", text)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free now (the hub binds it right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def check_endpoint(text: str) -> str:
    """``tcp/HOST:PORT`` (or udp/quic/...); a one-line error for anything else."""
    from splitinfer.core.errors import UserError

    proto, sep, rest = text.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or not proto or not colon or not host or not port.isdigit():
        raise UserError(f"endpoint must look like tcp/HOST:PORT, got {text!r}")
    return text
