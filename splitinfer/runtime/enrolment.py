"""How the coordinator enrols its members: their credentials, their pair keys, its own login.

The coordinator holds the master secret; :class:`Enrolment` turns it into what each party gets:

- a worker it starts gets a :class:`~splitinfer.core.credential.Credential` for the UAVs it
  hosts (their K_i and the link password; under ``--tls`` a certificate from the swarm's CA,
  one UAV per worker, since a certificate names one member), never the master;
- every UAV, once its hello is admitted, gets its pair keys K_ij in a ``keys`` message sealed
  and encrypted under its own K_i (:meth:`keys_message`);
- the coordinator's own session logs in with the link password, or under ``--tls`` with its
  own certificate (``coordinator``) and the swarm's access-control rules (:meth:`login`).
"""
from __future__ import annotations

from splitinfer.core.credential import Credential, issue
from splitinfer.core.keyring import MasterKeys
from splitinfer.core.messages import encode_msg


class Enrolment:
    def __init__(self, master: bytes, swarm: str, n_uavs: int, tls: bool = False) -> None:
        from splitinfer.core.pki import Authority, member_name

        self._master = master
        self.swarm = swarm
        self.n_uavs = n_uavs
        self.keys = MasterKeys(master, n_uavs)
        self.authority = Authority(master) if tls else None
        self._identity = self.authority.issue(member_name(None)) if tls else None

    @property
    def tls(self) -> bool:
        return self.authority is not None

    def credential(self, uavs) -> Credential:
        """The credential of a worker hosting ``uavs`` (one UAV under ``--tls``)."""
        return issue(self._master, uavs, self.authority, self.n_uavs if self.tls else None)

    def keys_message(self, uav: int) -> bytes:
        """UAV ``uav``'s pair keys, for it alone (the seal encrypts the message)."""
        return encode_msg("keys", uav=uav, pairs={str(j): k.hex() for j, k in self.keys.pairs_of(uav).items()})

    def login(self, mode: str = "peer") -> dict:
        """:func:`devices.zconf.open_session`'s authentication for the coordinator's session."""
        from devices.zacl import access_control

        if not self.tls:
            return {"secret": self._master}
        return {"tls": self._identity,
                "access": None if mode == "client" else access_control(self.swarm, self.n_uavs)}

    def endpoint(self, endpoint: str) -> str:
        """``endpoint`` as this swarm's links speak it (``tls/...`` under ``--tls``)."""
        from devices.zconf import tls_endpoint

        return tls_endpoint(endpoint) if self.tls else endpoint
