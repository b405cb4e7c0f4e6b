"""The coordinator's start-up handshake and its shut-down: join, configure, stop the workers.

Workers say hello (each as the device kind the scenario gives it), their control publishers
match, then each gets one ``configure`` message (net, weights, costs, channel, grid) and answers
``configured``; at the end each gets ``stop`` and answers ``bye`` with its counters.

:class:`Handshake` is a part of :class:`splitinfer.runtime.coordinator.Coordinator`.
"""
from __future__ import annotations

import time

from devices.zconf import WARM_BYTES
from splitinfer.core.errors import UserError
from splitinfer.core.wire import encode_msg
from splitinfer.runtime.assets import weights_msg


# How long a worker waits for every peer's subscriber to match. On a quiet host the mesh forms in
# well under a second; at load 30 on 2 cores it took 28-48 s, so leave room inside the 60 s
# configure deadline rather than failing a start-up that would have succeeded.
PEER_MATCH_TIMEOUT_S = 45.0


class Handshake:
    """Bring the workers up to a configured swarm, and take them down."""

    def _wait_hellos(self, deadline: float) -> None:
        expected = [u for u in range(self.s.uavs) if u not in self.lost]  # not those joining later
        self.pump.until(lambda: all(u in self.hello for u in expected), deadline, startup=True)
        if not all(u in self.hello for u in expected):
            missing = sorted(set(expected) - set(self.hello))
            raise UserError(f"UAV worker(s) {missing} did not join within {self.conf.join_timeout_s:.0f} s")
        for uav, h in sorted(self.hello.items()):
            kind = self.kinds[uav].name
            if h.get("device") != kind:
                raise UserError(f"UAV {uav} joined as {h.get('device')}, the scenario has it as {kind}")
        # control publishers must match before anything is put on them
        pending = set(expected)
        while pending and time.monotonic() < deadline:
            pending = {u for u in pending if not self.swarm.matched(u)}
            if pending:
                self.pump.wait(0.01)
        if pending:
            raise UserError(f"UAV worker(s) {sorted(pending)} never subscribed to their control key")

    def _configure(self, deadline: float) -> None:
        s = self.s
        expected = [u for u in range(s.uavs) if u not in self.lost]
        msg = self._configure_msg(warm=True)
        for uav in expected:  # the blank payload maps the coordinator's shared memory in the worker now
            self.swarm.send(uav, msg, bytes(WARM_BYTES))
        self.pump.until(lambda: all(u in self.configured for u in expected), deadline)
        bad = {u: c for u, c in self.configured.items() if not c.get("ok")}
        reasons = [c["reason"] for c in bad.values() if c.get("reason")]
        if reasons:
            raise UserError(reasons[0])
        if not all(u in self.configured for u in expected) or bad:
            missing = sorted(set(expected) - set(self.configured))
            first = (missing or sorted(bad))[0]
            tail = self.swarm.log_tail(first, 2)
            raise UserError(f"swarm did not form: UAVs {missing or sorted(bad)} could not reach every peer"
                            + (f" ({next(iter(bad.values())).get('unmatched', [])[:2]})" if bad else "")
                            + (f"; UAV {first} said: {tail}" if tail else ""))
        for uav in expected:
            self.hooks.worker(uav, "ready")

    def _configure_msg(self, match_timeout_s: float = PEER_MATCH_TIMEOUT_S, warm: bool = False) -> bytes:
        """The ``configure`` message (net, weights, costs, channel, grid, the roster now). ``warm``
        (the swarm's first configure, when every worker's roster names every peer): each worker
        sends each peer a ``warm`` message, so no pair maps shared memory during a request; a
        joiner does not (its peers learn its session at the next slot and would refuse it)."""
        import dataclasses

        s, specs = self.s, self.assets.specs
        return encode_msg(
            "configure", run=self.records.run_id, net=s.net, seed=s.seed, weights=weights_msg(s),
            clock=self.worker_clock(), dilation=self.dilation,
            specs=[sp.to_json() for sp in specs], mults={str(l.index): l.mults for l in self.profile.layers},
            weight_bytes={str(l.index): l.weight_bytes for l in self.profile.layers},
            in_shapes={str(l.index): list(self.profile.input_shape if l.index == 1 else
                                          self.profile.layers[l.index - 2].out_shape) for l in self.profile.layers},
            channel=dataclasses.asdict(s.channel), grid=dataclasses.asdict(s.grid), roster=self._roster(),
            peers=list(range(s.uavs)), memory_mode=s.memory_mode, match_timeout_s=match_timeout_s, radio=self.conf.hosts.radio,
            warm=warm,
        )

    def _roster(self) -> dict[str, str]:
        """UAV -> its live session id, for every UAV in the swarm now (workers accept only these)."""
        sids = self.swarm.verifier.roster
        return {str(u): sids[u] for u in sorted(sids) if u >= 0 and u not in self.lost}

    def _rejections(self) -> dict[str, int]:
        """Samples rejected by reason, the coordinator's and every worker's that said bye."""
        from collections import Counter

        total = Counter(self.swarm.rejections.to_json())
        for st in self.stats.values():
            total.update({k: int(v) for k, v in (st.get("rejected") or {}).items() if isinstance(v, int)})
        return dict(sorted(total.items()))

    def _stop_workers(self) -> None:
        self.stopping = True
        live = [u for u in range(self.s.uavs) if u not in self.lost and u in self.hello]
        for u in live:
            try:
                self.swarm.send(u, encode_msg("stop", run=self.records.run_id))
            except Exception:
                pass
        self.pump.until(lambda: all(u in self.stats for u in live), time.monotonic() + 5.0)
        self.swarm.stop_processes()
