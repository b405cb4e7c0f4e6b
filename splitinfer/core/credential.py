"""A member's credential: what a worker holds to join a swarm as one UAV (or a few), and no more.

The coordinator holds the master secret (:mod:`splitinfer.core.secret`); a worker holds a
:class:`Credential` made from it: per hosted UAV i its enrolment key K_i
(:func:`splitinfer.core.keyring.member_key`), the swarm's Zenoh link password, and, for
``--tls``, its certificate and key from the swarm's CA (:mod:`splitinfer.core.pki`) with the
swarm's size, which the access-control rules are written for. It travels as one line of JSON
text: in a spawned worker's environment (``SPLITINFER_CREDENTIAL``), on the fork server's private
pipe, or in a file an operator made for a board with ``splitinfer credential --uav I``. It is
never put on a command line or printed by the runtime.

A worker given the master secret instead (``--secret-file``, ``$SPLITINFER_SECRET``) derives its
own credential from it: that host could then act as any member, so boards should be given
credentials.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from splitinfer.core.auth import derive
from splitinfer.core.errors import UserError
from splitinfer.core.keyring import KEY_BYTES, member_key
from splitinfer.core.pki import Authority, TlsIdentity, member_name

ENV = "SPLITINFER_CREDENTIAL"
_FORMAT = "splitinfer-credential/1"


def link_password(master: bytes) -> str:
    """The swarm's Zenoh user/password secret: every member's links present it."""
    return derive(master, "zenoh").hex()


@dataclass(frozen=True)
class Credential:
    members: dict[int, bytes] = field(repr=False)  # hosted UAV -> its K_i
    link: str = field(default="", repr=False)  # the Zenoh link password
    tls: TlsIdentity | None = field(default=None, repr=False)
    swarm_size: int | None = None  # with tls: how many UAVs the access-control rules name

    def to_text(self) -> str:
        d = {"format": _FORMAT, "members": {str(u): k.hex() for u, k in sorted(self.members.items())},
             "link": self.link}
        if self.tls is not None:
            d.update(tls=self.tls.to_json(), swarm_size=self.swarm_size)
        return json.dumps(d, separators=(",", ":"))

    @classmethod
    def from_text(cls, text: str, where: str = "the credential") -> "Credential":
        try:
            d = json.loads(text)
            if d.get("format") != _FORMAT:
                raise ValueError("not a splitinfer credential")
            members = {int(u): bytes.fromhex(k) for u, k in d["members"].items()}
            if not members or any(len(k) != KEY_BYTES or u < 0 for u, k in members.items()):
                raise ValueError("bad member keys")
            tls = TlsIdentity.from_json(d["tls"]) if d.get("tls") else None
            size = int(d["swarm_size"]) if tls is not None else None
            return cls(members, str(d["link"]), tls, size)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise UserError(f"{where} is not a splitinfer credential ({exc}); make one with "
                            "splitinfer credential --uav I") from None

    def check_hosts(self, uavs) -> None:
        """A one-line error unless this credential is every one of ``uavs``'."""
        missing = sorted(set(uavs) - set(self.members))
        if missing:
            raise UserError(f"the credential is for UAV{'s' if len(self.members) > 1 else ''} "
                            f"{', '.join(map(str, sorted(self.members)))}, not {', '.join(map(str, missing))}")


def issue(master: bytes, uavs, authority: Authority | None = None, swarm_size: int | None = None) -> Credential:
    """The credential of a worker hosting ``uavs``; with ``authority``, a certificate for it too
    (one UAV per certificate: its common name is the UAV's)."""
    uavs = sorted(set(int(u) for u in uavs))
    tls = None
    if authority is not None:
        if len(uavs) != 1:
            raise UserError("under --tls a worker hosts one UAV (its certificate names it)")
        if swarm_size is None:
            raise ValueError("a TLS credential needs the swarm's size")
        tls = authority.issue(member_name(uavs[0]))
    return Credential({u: member_key(master, u) for u in uavs}, link_password(master), tls, swarm_size)


def resolve(credential_file: str | None, uavs, secret_file: str | None = None) -> Credential:
    """A worker's credential for hosting ``uavs``: ``--credential FILE``, else one derived from the
    master secret of ``--secret-file FILE``, else ``$SPLITINFER_CREDENTIAL``, else one derived from
    ``$SPLITINFER_SECRET``; a one-line error if there is none, or it is not every one of ``uavs``'."""
    from splitinfer.core import secret

    if credential_file:
        path = Path(credential_file)
        try:
            cred = Credential.from_text(path.read_text(), f"--credential {credential_file}")
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"cannot read --credential {credential_file}: {exc}") from None
    elif not secret_file and os.environ.get(ENV):
        cred = Credential.from_text(os.environ[ENV], f"${ENV}")
    elif secret_file or os.environ.get(secret.ENV):
        cred = issue(secret.resolve(secret_file, generate=False), uavs)
    else:
        raise UserError(f"no credential: pass --credential FILE (made by splitinfer credential --uav I) "
                        f"or set ${ENV}")
    cred.check_hosts(uavs)
    return cred


def child_env(credential: Credential) -> dict[str, str]:
    """What a spawned worker's environment needs to join with this credential."""
    return {ENV: credential.to_text()}
