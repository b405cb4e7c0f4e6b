"""Starting the worker processes of a swarm the coordinator starts itself (not ``--external``).

Every UAV runs in a worker process, grouped by :func:`devices.grouping.plan_groups`; a UAV a
fault kills, freezes or starts late gets a process of its own, so its fault hits it alone, and
one a fault starts mid-run (a join, a restart) is spawned alone. :class:`WorkerStarter` owns
where the workers connect (the hub as this host reaches it) and each UAV's ``--device``.
"""
from __future__ import annotations


class WorkerStarter:
    def __init__(self, swarm, hosts, kinds: list, hub: str, hooks) -> None:
        self._swarm = swarm
        self._hosts = hosts  # each UAV's command prefix and extra flags
        self._kinds = kinds
        self._hub = hub
        self._hooks = hooks

    def start(self, uavs: list[int], alone: set[int], per_process: int | None, start_method: str) -> int:
        """Start ``uavs``' workers (those in ``alone`` one to a process); how many processes run."""
        from devices.grouping import plan_groups

        swarm, hosts, kinds = self._swarm, self._hosts, self._kinds
        groups = [[u] for u in uavs if u in alone]
        groups += plan_groups([u for u in uavs if u not in alone], per_process)
        swarm.start_groups([[(u, self._device_arg(kinds[u])) for u in g] for g in groups], self._hub,
                           {u: hosts.worker_args(u) for u in uavs}, {u: hosts.prefix(u) for u in uavs})
        processes = len(swarm.procs)
        for members in groups:
            for u in members:
                self._hooks.worker(u, "starting", f"{kinds[u].name}, process {swarm.group_of[u] + 1} of "
                                                  f"{processes} ({start_method})")
        return processes

    def spawn(self, uav: int) -> None:
        """Start UAV ``uav``'s worker alone (a fault's join or restart)."""
        self._swarm.spawn(uav, self._device_arg(self._kinds[uav]), self._hub, self._hosts.worker_args(uav),
                          prefix=self._hosts.prefix(uav))
        self._hooks.worker(uav, "starting", self._kinds[uav].name)

    def _device_arg(self, kind) -> str:
        """A spawned worker's ``--device``: a built-in kind's name, or a file holding the kind."""
        from splitinfer.core.config import DEVICE_KINDS
        from splitinfer.core.config.kinds import kind_table

        if kind.name in DEVICE_KINDS:
            return kind.name
        return str(self._swarm.private_file(f"{kind.name}.toml", kind_table(kind)))


def local_endpoint(listen: str) -> str:
    """Where workers on this host connect for a hub listening on ``listen``."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"
