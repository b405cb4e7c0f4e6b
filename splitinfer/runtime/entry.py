"""Entering a slot: the workers learn its positions and the layers to hold, and confirm.

Each living worker gets a ``slot`` message (positions, the layers it holds, one entry of
``uses`` per request that runs a layer on it, the roster) and answers ``slot_ready``, refusing a
set over its budget; under ``--radio tc`` the kernel's link rates follow the slot's positions
too. When a loss mid-slot moves requests onto UAVs that lack their layers, those UAVs are told
their grown sets for the same slot (:meth:`SlotEntry.load`).

:class:`SlotEntry` owns the slot the swarm is in: its number, positions and link rates, the
layers each UAV holds in it, and the workers' answers to it.
"""
from __future__ import annotations

import time

from splitinfer.core.channel import rate_table_bps
from splitinfer.core.plan import layers_held
from splitinfer.core.messages import encode_msg


class SlotEntry:
    def __init__(self, swarm, pump, membership, hosts, records, hooks) -> None:
        self._swarm = swarm
        self._pump = pump
        self._membership = membership
        self._hosts = hosts  # their links follow the slot's rates
        self._records = records  # the memory each UAV's answer reports
        self._hooks = hooks
        self._slot: int | None = None
        self._positions: dict[int, int] = {}
        self._rates: dict[tuple[int, int], float] = {}  # (i, k) -> bits/s at the slot's positions
        self._holds: dict[int, set[int]] = {}
        self._answers: dict[int, dict] = {}  # uav -> its slot_ready message

    # --- what others ask -----------------------------------------------------------------------

    @property
    def slot(self) -> int | None:
        return self._slot

    def positions(self) -> dict[int, int]:
        return dict(self._positions)

    def rate(self, i: int, k: int) -> float:
        """The link rate (bits/s) from UAV ``i`` to UAV ``k`` at the slot's positions."""
        return self._rates[(i, k)]

    def holds(self) -> dict[int, set[int]]:
        """Per UAV, the layers it holds in this slot."""
        return {u: set(h) for u, h in self._holds.items()}

    def living(self) -> list[int]:
        """The UAVs of this slot still in the swarm."""
        return [u for u in self._membership.alive() if u in self._positions]

    def answers(self) -> dict[int, dict]:
        return dict(self._answers)

    def answered(self, uav: int, msg: dict) -> None:
        self._answers[uav] = msg

    def reset(self) -> None:
        """A new session: no answer of an earlier one counts."""
        self._answers = {}

    # --- entering, and loading more ------------------------------------------------------------

    def enter(self, t: int, plan, reqs, scenario, dilation: float) -> dict[int, str]:
        """Enter slot ``t`` with ``plan`` for ``reqs``; the reasons of the UAVs that refused it."""
        membership = self._membership
        live = membership.alive()
        uses = layers_held(live, {r.request_id: plan.routes[r.request_id] for r in reqs})
        self._slot, self._positions = t, dict(plan.positions)
        self._holds = {u: set(uses[u]) for u in live}
        self._answers = {}
        self._rates = rate_table_bps(scenario.channel.channel(), scenario.grid.grid(), plan.positions)
        # the kernel's link rates (under --radio tc) follow the slot's positions, as the workers' do;
        # under time dilation F every modeled second lasts F wall seconds, so a link carries rho / F
        f = dilation or 1.0
        self._hosts.enter_slot({k: r / f for k, r in self._rates.items()})
        for u in live:
            self._swarm.send(u, encode_msg("slot", slot=t, positions={str(k): v for k, v in plan.positions.items()},
                                           hold=sorted(set(uses[u])), uses=sorted(uses[u]),
                                           roster=membership.roster()))
        self._pump.until(lambda: all(u in self._answers for u in live if not membership.is_lost(u)),
                         time.monotonic() + 120.0)
        refused = {}
        for u, ready in self._answers.items():
            self._records.note_memory(u, ready)
        for u in live:
            ready = self._answers.get(u)
            if membership.is_lost(u):
                continue  # lost while the slot was entered: its requests were recovered, or fail as left
            if ready is None:
                refused[u] = f"UAV {u} did not confirm slot {t + 1}"
            elif not ready.get("ok"):
                refused[u] = ready.get("reason", f"UAV {u} refused slot {t + 1}")
            else:
                self._hooks.worker(u, "ready", f"holds {ready.get('hold')}")
        for u, why in refused.items():
            self._hooks.worker(u, "refused", why)
        return refused

    def grow(self, routes) -> dict[int, set[int]]:
        """Add to each UAV's layers those ``routes`` (of this slot) put on it; the UAVs whose sets
        grew, each with the layers it gained."""
        grow: dict[int, set[int]] = {}
        for route in routes:
            for j, u in enumerate(route, start=1):
                if j not in self._holds.setdefault(u, set()):
                    grow.setdefault(u, set()).add(j)
        for u in grow:
            self._holds[u] |= grow[u]
        return grow

    def load(self, uavs: list[int], uses: dict[int, list[int]], wait_s: float) -> dict[int, str]:
        """Tell ``uavs`` their grown layer sets for this slot (``uses``: each UAV's layers, one entry
        per request, the old routes and the new); the reasons of those refusing within ``wait_s``."""
        membership = self._membership
        for u in uavs:  # only theirs: the slot's own answers may still be coming in (a loss mid-enter)
            self._answers.pop(u, None)
            self._swarm.send(u, encode_msg("slot", slot=self._slot, hold=sorted(self._holds[u]),
                                           uses=sorted(uses[u]),
                                           positions={str(k): v for k, v in self._positions.items()},
                                           roster=membership.roster()))

        def answered(u: int) -> bool:  # to this load, not to the slot's first message
            ready = self._answers.get(u)
            return ready is not None and (not ready.get("ok") or set(ready.get("hold", [])) >= self._holds[u])

        self._pump.until(lambda: all(answered(u) or membership.is_lost(u) for u in uavs),
                         time.monotonic() + wait_s)
        refused = {}
        for u in uavs:
            ready = self._answers.get(u)
            if ready is None or not ready.get("ok") or not answered(u):
                refused[u] = (ready or {}).get("reason", f"UAV {u} did not load its new layers")
        return refused
