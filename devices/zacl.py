"""Zenoh access control for a swarm under ``--tls``: what each member may put, subscribe to and
declare, by the common name of the certificate it linked with.

What each role does on the wire (``P`` = ``splitinfer/<swarm>``, see :mod:`splitinfer.core.keys`):

- the coordinator puts on ``P/ctl/<i>`` (every UAV's control key), subscribes to ``P/up``,
  declares its liveliness token ``P/coord/<run>`` and watches ``P/alive/*`` (a liveliness
  subscriber with history, which queries the tokens alive now);
- UAV i puts on ``P/data/<k>`` (its next hops' activation chunks), ``P/ctl/<k>`` (acks and
  ``warm`` to its peers) and ``P/up``; it subscribes to ``P/ctl/<i>`` and ``P/data/<i>`` only,
  declares ``P/alive/<i>`` and watches ``P/coord/*``.

The rules allow exactly that on the receiving side (``ingress``: what a peer accepts from a
member) and deny the rest (``default_permission: deny``): a member's subscription to another
UAV's data or control key, or to ``P/up``, or to ``P/**``, is not accepted by any peer, so
nothing is sent to it; a token in another UAV's name is not accepted either. What a session
sends itself (``egress``) is allowed to every member, since each peer already checks what it
takes in. Zenoh enforces the rules in the instance that holds them, and in a peer mesh every
link ends at two peers: so every session of the swarm holds them, the coordinator's and every
worker's. Wrong keys are not the only defence: a put a member may make (a frame on another
UAV's data key) still has to carry that member's own seal (:mod:`splitinfer.core.auth`).
"""
from __future__ import annotations

from splitinfer.core.keys import key_alive, key_coord, key_ctl, key_data, key_up
from splitinfer.core.pki import member_name

_EVERY = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
          "liveliness_query", "declare_liveliness_subscriber"]


def _rule(rid: str, messages: list[str], keys: list[str], flows=("ingress",)) -> dict:
    return {"id": rid, "messages": messages, "flows": list(flows), "permission": "allow", "key_exprs": keys}


def access_control(swarm: str, members: int) -> dict:
    """The ``access_control`` section of every session of a swarm of ``members`` UAVs."""
    uavs = [member_name(u) for u in range(members)]
    coordinator = member_name(None)
    watch = ["declare_liveliness_subscriber", "liveliness_query"]
    rules = [
        _rule("send", _EVERY, ["**"], flows=("egress",)),
        _rule("uav-puts", ["put"], [key_up(swarm), key_data(swarm, "*"), key_ctl(swarm, "*")]),
        _rule("uav-watches", watch, [key_coord(swarm)]),
        _rule("uav-replies", ["reply"], [key_alive(swarm)]),
        _rule("coordinator-puts", ["put"], [key_ctl(swarm, "*")]),
        _rule("coordinator-own", ["declare_subscriber"], [key_up(swarm)]),
        _rule("coordinator-token", ["liveliness_token", "reply"], [key_coord(swarm)]),
        _rule("coordinator-watches", watch, [key_alive(swarm)]),
    ]
    rules += [_rule(f"own-{name}", ["declare_subscriber", "liveliness_token"],
                    [key_ctl(swarm, u), key_data(swarm, u), key_alive(swarm, u)]) for u, name in enumerate(uavs)]
    subjects = [{"id": "anyone"}, {"id": coordinator, "cert_common_names": [coordinator]}]
    subjects += [{"id": name, "cert_common_names": [name]} for name in uavs]
    policies = [{"id": "send", "rules": ["send"], "subjects": ["anyone"]},
                {"id": "coordinator", "rules": ["coordinator-puts", "coordinator-own", "coordinator-token",
                                                "coordinator-watches"], "subjects": [coordinator]}]
    if uavs:
        policies.append({"id": "uavs", "rules": ["uav-puts", "uav-watches", "uav-replies"], "subjects": uavs})
    policies += [{"id": f"own-{name}", "rules": [f"own-{name}"], "subjects": [name]} for name in uavs]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def login(credential, swarm: str, mode: str = "peer") -> dict:
    """How a member's session authenticates: :func:`devices.zconf.open_session`'s ``password``, or
    ``tls`` and ``access`` where its credential holds a certificate. A star's client holds no
    rules: its router, which sees every member's link, enforces them."""
    if credential is None:
        return {}
    if credential.tls is None:
        return {"password": credential.link}
    return {"tls": credential.tls,
            "access": None if mode == "client" else access_control(swarm, credential.swarm_size)}
