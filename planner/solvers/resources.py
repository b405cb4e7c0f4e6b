"""Residual memory and compute per UAV while a planner fills a slot (eqs. 8a, 8b).

:class:`Ledger` tracks what each UAV has left. :class:`Lookahead` adds the look-ahead that makes
masks safe: it keeps a *witness*, a placement of every layer still to come (this request's and
the slot's later requests') that fits the residual resources. A candidate UAV for the next layer
is allowed only if a witness still exists after taking it, so a planner that only picks allowed
UAVs can never be forced into a violation later in the slot. The witness is found by first-fit
packing; when no packing is found for the whole slot (the slot asks for more than the swarm
has), the look-ahead degrades to "fits now" and the resulting plan shows the violation.
"""
from __future__ import annotations

from collections import Counter

from splitinfer.core.caps import added_weight_bytes, held_weight_bytes, per_request, within_cap
from splitinfer.core.plan import SwarmState


class _HeldOrPlanned:
    """Layers a UAV holds, or that the witness already places on it (a container for caps)."""

    __slots__ = ("resident", "planned")

    def __init__(self, resident: set[int], planned: Counter) -> None:
        self.resident, self.planned = resident, planned

    def __contains__(self, j: object) -> bool:
        return j in self.resident or self.planned[j] > 0


class Ledger:
    """What each UAV has left this slot; ``candidates`` never offers a UAV that would break a cap."""

    def __init__(self, state: SwarmState) -> None:
        self.state = state
        self.profile = state.profile
        self.memory_mode = state.scenario.memory_mode
        self.per_request = per_request(self.memory_mode)
        self.mem_left = {u.uav_id: u.kind.memory_bytes for u in state.uavs}
        self.cpu_left = {u: state.compute_cap(u) for u in state.uav_ids}
        self.resident: dict[int, set[int]] = {u: set() for u in state.uav_ids}

    def mem_cost(self, uav: int, j: int) -> int:
        return added_weight_bytes(self.profile.layers[j - 1].weight_bytes, j, self.resident[uav], self.memory_mode)

    def fits(self, uav: int, j: int) -> bool:
        return (self.mem_cost(uav, j) <= self.mem_left[uav]
                and within_cap(self.profile.layers[j - 1].mults, self.cpu_left[uav]))

    def candidates(self, j: int) -> list[int]:
        """UAVs that can take layer j; all UAVs if none can (the plan will then show a violation)."""
        ok = [u for u in self.state.uav_ids if self.fits(u, j)]
        return ok or list(self.state.uav_ids)

    def take(self, uav: int, j: int) -> None:
        self.mem_left[uav] -= self.mem_cost(uav, j)
        self.cpu_left[uav] -= self.profile.layers[j - 1].mults
        self.resident[uav].add(j)


class Lookahead(Ledger):
    """A ledger that places layers in a fixed order and only offers UAVs that keep the rest packable.

    ``n_requests`` requests of ``L`` layers each are placed request by request, layer by layer.
    :meth:`allowed` lists the UAVs for the next layer that leave a feasible completion;
    :meth:`take_next` commits one of them.
    """

    def __init__(self, state: SwarmState, n_requests: int) -> None:
        super().__init__(state)
        L = self.profile.n_layers
        self.items = [j for _ in range(n_requests) for j in range(1, L + 1)]
        self.pos = 0
        self.ids = list(state.uav_ids)
        self._c = [0.0] + [layer.mults for layer in self.profile.layers]
        self._m = [0] + [layer.weight_bytes for layer in self.profile.layers]
        self._cache: dict[int, list[int] | None] = {}
        self._set_witness(self._complete(0, None))
        self.packable = self.witness is not None  # False: the slot cannot be served within the caps

    # -- witness bookkeeping -------------------------------------------------------------
    def _set_witness(self, witness: list[int] | None) -> None:
        self.witness = witness
        self.w_cpu = {u: 0.0 for u in self.ids}
        self.w_layers: dict[int, Counter] = {u: Counter() for u in self.ids}
        if witness is not None:
            for j, u in zip(self.items[self.pos:], witness):
                self.w_cpu[u] += self._c[j]
                self.w_layers[u][j] += 1
        self.w_mem = {u: self._wmem(u) for u in self.ids}

    def _wmem(self, u: int) -> int:
        return held_weight_bytes(self._m, self.w_layers[u].elements(), self.memory_mode, held=self.resident[u])

    def _complete(self, start: int, first: int | None) -> list[int] | None:
        """First-fit packing of items[start:] (items[start] forced onto ``first``), or None."""
        cpu = dict(self.cpu_left)
        mem = dict(self.mem_left)
        hosted = {u: set(self.resident[u]) for u in self.ids}
        rest = list(range(start, len(self.items)))
        out: dict[int, int] = {}

        def put(k: int, u: int) -> bool:
            j = self.items[k]
            need_m = added_weight_bytes(self._m[j], j, hosted[u], self.memory_mode)
            if need_m > mem[u] or not within_cap(self._c[j], cpu[u]):
                return False
            mem[u] -= need_m
            cpu[u] -= self._c[j]
            hosted[u].add(j)
            out[k] = u
            return True

        if first is not None:
            if not put(start, first):
                return None
            rest = rest[1:]
        # big layers first (first-fit decreasing), preferring UAVs that already hold the weights
        for k in sorted(rest, key=lambda k: (-self._m[self.items[k]], -self._c[self.items[k]])):
            j = self.items[k]
            order = sorted(self.ids, key=lambda u: (j not in hosted[u] or self.per_request, -cpu[u]))
            if not any(put(k, u) for u in order):
                return None
        return [out[k] for k in range(start, len(self.items))]

    # -- public ----------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.pos >= len(self.items)

    def _fast_ok(self, u: int) -> bool:
        """Swap the next item onto ``u`` in the current witness and keep everything else."""
        j = self.items[self.pos]
        extra = added_weight_bytes(self._m[j], j, _HeldOrPlanned(self.resident[u], self.w_layers[u]), self.memory_mode)
        return (within_cap(self.w_cpu[u] + self._c[j], self.cpu_left[u])
                and self.w_mem[u] + extra <= self.mem_left[u])

    def ok(self, u: int) -> bool:
        """May the next layer go to UAV ``u`` without making the rest of the slot unpackable?"""
        if self.witness is None:
            return self.fits(u, self.items[self.pos])
        if u == self.witness[0] or self._fast_ok(u):
            return True
        if u not in self._cache:
            self._cache[u] = self._complete(self.pos, u)
        return self._cache[u] is not None

    def allowed(self) -> list[int]:
        """UAVs the next layer may go to; every roster UAV if none fits (a violation follows)."""
        ok = [u for u in self.ids if self.ok(u)]
        return ok or list(self.ids)

    def take_next(self, u: int) -> None:
        j = self.items[self.pos]
        w = self.witness
        if w is None:
            new = None
        elif u == w[0] or self._fast_ok(u):
            new = w[1:]
        else:
            new = self._cache.get(u)
            new = new[1:] if new is not None else None
        self.take(u, j)
        self.pos += 1
        self._cache = {}
        if w is not None and new is not None and u != w[0] and len(new) == len(w) - 1 and new == w[1:]:
            # fast swap: only the next item moved; update totals incrementally
            self.w_cpu[w[0]] -= self._c[j]
            self.w_layers[w[0]][j] -= 1
            for v in {u, w[0]}:
                self.w_mem[v] = self._wmem(v)
            self.witness = new
        elif w is not None and new is not None and u == w[0]:
            self.w_cpu[u] -= self._c[j]
            self.w_layers[u][j] -= 1
            self.w_mem[u] = self._wmem(u)
            self.witness = new
        else:
            self._set_witness(new)
            if new is None and not self.done:
                self._set_witness(self._complete(self.pos, None))


def packable(state: SwarmState) -> bool:
    """Whether the slot's requests can all be placed within memory and compute caps (first-fit)."""
    return Lookahead(state, len(state.requests)).packable
