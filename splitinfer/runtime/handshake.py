"""Configuring the workers: the ``configure`` message and the workers' ``configured`` answers.

Once the workers have said hello (:mod:`splitinfer.runtime.membership`), each gets one
``configure`` message (net, weights, costs, channel, grid, the roster) and answers
``configured``; a session after the first configures them again under its run id, which resets
them, and a UAV that joins mid-run is configured alone. :class:`Handshake` owns the scenario the
workers are configured for and their answers to the latest ``configure``.
"""
from __future__ import annotations

import dataclasses

from devices.zconf import WARM_BYTES
from splitinfer.core.errors import UserError
from splitinfer.core.messages import encode_msg
from splitinfer.runtime.assets import weights_msg


# How long a worker waits for every peer's subscriber to match. On a quiet host the mesh forms in
# well under a second; at load 30 on 2 cores it took 28-48 s, so leave room inside the 60 s
# configure deadline rather than failing a start-up that would have succeeded.
PEER_MATCH_TIMEOUT_S = 45.0


class Handshake:
    """Configure the swarm (or one UAV of it) and collect the answers."""

    def __init__(self, swarm, pump, assets, records, dilation, conf, hooks) -> None:
        self._swarm = swarm
        self._pump = pump
        self._assets = assets  # the net's profile and unit specs
        self._records = records  # the session's run id
        self._dilation = dilation  # F, as it is when a message is made
        self._conf = conf  # the backend and the radio
        self._hooks = hooks
        self._scenario = conf.scenario
        self._answers: dict[int, dict] = {}  # uav -> its configured message

    def use(self, scenario) -> None:
        """The scenario the workers are configured for from now on (a UAV joining is too)."""
        self._scenario = scenario

    def reset(self) -> None:
        """A new session: the answers to the earlier ``configure`` are forgotten."""
        self._answers = {}

    def answered(self, uav: int, msg: dict) -> None:
        self._answers[uav] = msg

    def answer(self, uav: int) -> dict | None:
        """UAV ``uav``'s answer to its latest ``configure``; None while it has not answered."""
        return self._answers.get(uav)

    def configure(self, expected: list[int], roster: dict[str, str], deadline: float) -> None:
        """Configure the ``expected`` UAVs and wait for each to answer; a one-line error if one
        cannot serve or the swarm did not form by ``deadline``."""
        msg = self.message(roster, warm=True)
        for uav in expected:  # the blank payload maps the coordinator's shared memory in the worker now
            self._swarm.send(uav, msg, bytes(WARM_BYTES))
        self._pump.until(lambda: all(u in self._answers for u in expected), deadline)
        bad = {u: c for u, c in self._answers.items() if not c.get("ok")}
        reasons = [c["reason"] for c in bad.values() if c.get("reason")]
        if reasons:
            raise UserError(reasons[0])
        if not all(u in self._answers for u in expected) or bad:
            missing = sorted(set(expected) - set(self._answers))
            first = (missing or sorted(bad))[0]
            tail = self._swarm.log_tail(first, 2)
            raise UserError(f"swarm did not form: UAVs {missing or sorted(bad)} could not reach every peer"
                            + (f" ({next(iter(bad.values())).get('unmatched', [])[:2]})" if bad else "")
                            + (f"; UAV {first} said: {tail}" if tail else ""))
        for uav in expected:
            self._hooks.worker(uav, "ready")

    def configure_one(self, uav: int, roster: dict[str, str], match_timeout_s: float) -> None:
        """Configure UAV ``uav`` alone (it joins a running swarm); its answer comes in later."""
        self._answers.pop(uav, None)
        self._swarm.send(uav, self.message(roster, match_timeout_s=match_timeout_s))

    def message(self, roster: dict[str, str], match_timeout_s: float = PEER_MATCH_TIMEOUT_S,
                warm: bool = False) -> bytes:
        """The ``configure`` message (net, weights, costs, channel, grid, ``roster``: the UAVs in
        the swarm now). ``warm`` (the swarm's first configure, when every worker's roster names
        every peer): each worker sends each peer a ``warm`` message, so no pair maps shared memory
        during a request; a joiner does not (its peers learn its session at the next slot and
        would refuse it)."""
        s, profile = self._scenario, self._assets.profile
        return encode_msg(
            "configure", run=self._records.run_id, net=s.net, seed=s.seed, weights=weights_msg(s),
            clock=self.worker_clock(), dilation=self._dilation.factor,
            specs=[sp.to_json() for sp in self._assets.specs], mults={str(l.index): l.mults for l in profile.layers},
            weight_bytes={str(l.index): l.weight_bytes for l in profile.layers},
            in_shapes={str(l.index): list(profile.input_shape if l.index == 1 else
                                          profile.layers[l.index - 2].out_shape) for l in profile.layers},
            channel=dataclasses.asdict(s.channel), grid=dataclasses.asdict(s.grid), roster=roster,
            peers=list(range(s.uavs)), memory_mode=s.memory_mode, match_timeout_s=match_timeout_s,
            radio=self._conf.hosts.radio, warm=warm,
        )

    def worker_clock(self) -> str:
        return "native" if self._conf.backend == "native" else self._scenario.clock
