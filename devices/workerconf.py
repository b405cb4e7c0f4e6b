"""What a worker process is told: the UAVs it hosts and how it reaches its swarm.

A :class:`WorkerConfig` describes one *group* (a worker process hosting one or more UAVs, each a
:class:`UavSpec`). It travels three ways: as JSON on the fork server's private pipe
(:meth:`WorkerConfig.to_json`, the credential included), as ``splitinfer worker`` flags for a
spawned interpreter (:meth:`WorkerConfig.argv`, the credential in the environment), and parsed
back from those flags by :mod:`splitinfer.cli.worker_cmd`. The credential
(:class:`splitinfer.core.credential.Credential`) is its UAVs' own, never the swarm's master secret.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from splitinfer.core.config.kinds import resolve_kind
from splitinfer.core.credential import Credential


@dataclass(frozen=True)
class UavSpec:
    uav_id: int
    device: str
    memory_bytes: int | None = None  # below the kind's budget, e.g. a board with less free memory


@dataclass(frozen=True)
class WorkerConfig:
    uavs: tuple[UavSpec, ...]
    connect: tuple[str, ...]
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    swarm: str = "swarm"
    join_timeout_s: float = 60.0  # how long to wait for the coordinator
    verbose: bool = False
    shared_memory: bool = True  # False: payloads cross the TCP link even between processes of one host
    credential: Credential | None = field(default=None, repr=False)  # its UAVs' keys, link password, certificate
    lease_s: float = 2.0  # Zenoh link lease: a frozen peer is dropped within it
    grace_s: float = 10.0  # how long the coordinator may be away before this worker gives up
    parent_pid: int | None = None  # exit at once when this process is gone (launch's workers)
    log_dir: str | None = None  # the launch's worker log folder, removed if the parent died
    mode: str = "peer"  # "client": a star's member, connected to the router at ``connect`` alone, listening nowhere

    def to_json(self) -> dict:
        """Everything, the credential included: for a private pipe (the fork server's), never a command line."""
        return {"uavs": [[u.uav_id, u.device, u.memory_bytes] for u in self.uavs], "connect": list(self.connect),
                "listen": list(self.listen), "swarm": self.swarm, "join_timeout_s": self.join_timeout_s,
                "verbose": self.verbose, "shared_memory": self.shared_memory, "credential": self.credential.to_text() if self.credential else None,
                "lease_s": self.lease_s, "grace_s": self.grace_s, "parent_pid": self.parent_pid,
                "log_dir": self.log_dir, "mode": self.mode}

    @classmethod
    def from_json(cls, d: dict) -> "WorkerConfig":
        return cls(tuple(UavSpec(int(i), str(dev), None if m is None else int(m)) for i, dev, m in d["uavs"]),
                   tuple(d["connect"]), tuple(d["listen"]), d["swarm"], float(d["join_timeout_s"]),
                   bool(d["verbose"]), bool(d["shared_memory"]), Credential.from_text(d["credential"]) if d.get("credential") else None, float(d["lease_s"]),
                   float(d["grace_s"]), None if d["parent_pid"] is None else int(d["parent_pid"]), d.get("log_dir"),
                   mode=d.get("mode", "peer"))

    def argv(self) -> list[str]:
        """The ``splitinfer worker`` flags that give this configuration (the credential goes in the
        environment, see :func:`splitinfer.core.credential.child_env`; ``grace_s`` follows the lease)."""
        out: list[str] = []
        budgets = any(u.memory_bytes is not None for u in self.uavs)  # then one per UAV
        for u in self.uavs:
            out += ["--uav-id", str(u.uav_id), "--device", u.device]
            if budgets:
                m = resolve_kind(u.device).memory_bytes if u.memory_bytes is None else u.memory_bytes
                out += ["--memory-mib", repr(m / (1 << 20))]
        for e in self.connect:
            out += ["--hub" if self.mode == "client" else "--connect", e]
        for e in self.listen:
            out += ["--listen", e]
        out += ["--swarm", self.swarm, "--join-timeout", repr(self.join_timeout_s), "--lease", repr(self.lease_s)]
        out += ["--tls"] if self.tls else []
        return out + (["--verbose"] if self.verbose else []) + ([] if self.shared_memory else ["--no-shared-memory"])

    @property
    def tls(self) -> bool:
        """Whether its links are mutual TLS (its credential holds a certificate)."""
        return self.credential is not None and self.credential.tls is not None
