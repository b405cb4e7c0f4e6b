"""One slot's decisions as a sequence, shared by the gym environment and the learned planners.

A :class:`SlotSession` walks a :class:`~splitinfer.core.plan.SwarmState` through the per-layer
formulation: first one *cell* decision per UAV (positions once per slot), then one *UAV*
decision per layer of every request in arrival order. At each step it gives the observation
vector, the action mask (no constraint violation is reachable through allowed actions; see
:mod:`planner.solvers.formations` and :class:`planner.solvers.resources.Lookahead`) and, after an action, the
reward: minus the latency the step adds, in units of ``scale`` (one request's compute on the
fastest device), using the same FIFO queues as :func:`splitinfer.core.latency.simulate` in request
order; the last step adds the exact correction, so an episode's rewards sum to minus the
slot's total queued latency from :func:`splitinfer.core.plan.evaluate`, divided by ``scale``.

The environment trains on sessions, and the learned planner runs a session on the runtime's
state with the trained policy, so training and serving see the same numbers.
"""
from __future__ import annotations

import numpy as np

from splitinfer.core.channel import transfer_s
from splitinfer.core.latency import QueueTracker, compute_s
from splitinfer.core.plan import SlotPlan, SwarmState, evaluate, in_fifo_order, rate_fn

from planner.solvers.formations import allowed_cells
from planner.solvers.resources import Lookahead

#: the most UAVs a learned policy's observation holds (slots beyond the roster read as absent)
MAX_UAVS = 8
N_GLOBAL = 8
N_PER_UAV = 11
N_PER_CELL = 5
REF_MULTS_PER_S = 560e6
VIOLATION_PENALTY = 1.0


def obs_size(n_cells: int) -> int:
    return N_GLOBAL + MAX_UAVS * N_PER_UAV + n_cells * N_PER_CELL


def n_actions(n_cells: int) -> int:
    return max(n_cells, MAX_UAVS)


class SlotSession:
    def __init__(self, state: SwarmState, masked: bool = True, max_uavs: int | None = MAX_UAVS,
                 rewarded: bool = True) -> None:
        from splitinfer.core.errors import UserError

        if max_uavs is not None and len(state.uavs) > max_uavs:
            raise UserError(f"the learned planners handle at most {max_uavs} UAVs, the roster has {len(state.uavs)}")
        self.state = state
        self.masked = masked
        self.rewarded = rewarded  # False when serving: the last step skips the exact correction (a whole simulate)
        self.profile = state.profile
        self.grid = state.grid
        self.ids = sorted(state.uav_ids)
        self.slot_of = {u: k for k, u in enumerate(self.ids)}
        self.e = state.mults_per_s()
        # per roster UAV (in ``ids`` order): e_i, compute cap and weight-memory budget
        self._e = np.array([self.e[u] for u in self.ids])
        self._cap = np.array([state.compute_cap(u) for u in self.ids])
        self._memory = np.array([float(state.kind(u).memory_bytes) for u in self.ids])
        self.compute_cap_total = sum(state.compute_cap(u) for u in self.ids)  # the swarm's mults a slot
        self.scale = state.latency_scale()
        self.reqs = in_fifo_order(state.requests)
        self.L = self.profile.n_layers
        self.n_cells = self.grid.n_cells
        self.placed: dict[int, int] = {}
        self.routes: dict[int, list[int]] = {r.request_id: [] for r in self.reqs}
        self.look = Lookahead(state, len(self.reqs))
        self.queues = QueueTracker(self.profile, self.ids)
        self.approx_total = 0.0
        self.violations = 0
        self.steps = 0
        self.step_ok = 0
        self._rates = None
        self._rate_rows: dict[int, np.ndarray] = {}  # holder -> its rate to each roster UAV (1.0 to itself)
        self._options: tuple[int, list[int]] | None = None  # (UAVs placed, cell_options) of this step
        #: mults of layers j..L at index j-1 (0 past the last layer)
        self.tail_mults = np.array([sum(l.mults for l in self.profile.layers[j - 1:]) for j in range(1, self.L + 2)]
                              + [0.0])
        hot = list(state.hot_cells)
        centers = np.array([self.grid.center_m(c) for c in range(self.n_cells)])
        self.centers = centers
        self.diag = float(np.hypot(self.grid.rows, self.grid.cols) * self.grid.cell_m)
        ref = centers[hot].mean(axis=0) if hot else centers.mean(axis=0)
        self._dist_hot = np.hypot(*(centers - ref).T) / self.diag
        #: each UAV's share of the slot's requests as their source
        self.source_share = {u: sum(r.source == u for r in self.reqs) / max(len(self.reqs), 1) for u in self.ids}
        self._hot = np.zeros(self.n_cells)
        self._hot[hot] = 1.0
        self.start_cells = state.positions()  # where each UAV starts the slot
        self._taken = np.zeros(self.n_cells)  # 1 where a UAV has been placed

    # -- progress --------------------------------------------------------------------------
    @property
    def positioning(self) -> bool:
        return len(self.placed) < len(self.ids)

    @property
    def done(self) -> bool:
        return not self.positioning and self.look.done

    def current(self):
        """The request and layer (1-based) the next placing step decides."""
        req = self.reqs[self.look.pos // self.L]
        return req, self.look.pos % self.L + 1

    @property
    def rates(self):
        if self._rates is None:
            self._rates = rate_fn(self.state, self.placed)
        return self._rates

    def rate_row(self, holder: int) -> np.ndarray:
        """``holder``'s link rate to each roster UAV, in ``ids`` order (1.0 to itself: no link)."""
        row = self._rate_rows.get(holder)
        if row is None:
            row = np.array([1.0 if u == holder else self.rates(holder, u) for u in self.ids])
            self._rate_rows[holder] = row
        return row

    # -- masks -----------------------------------------------------------------------------
    def cell_options(self) -> list[int]:
        """Cells the UAV being positioned may take (worked out once a step: the mask and the step both ask)."""
        if self._options is None or self._options[0] != len(self.placed):
            self._options = (len(self.placed), allowed_cells(self.state, self.placed, self.ids[len(self.placed)]))
        return self._options[1]

    def mask(self, size: int | None = None) -> np.ndarray:
        """Allowed actions, ``size`` long (default :func:`n_actions`): cells while positioning, UAV slots after."""
        m = np.zeros(n_actions(self.n_cells) if size is None else size, dtype=bool)
        if self.done:
            m[0] = True
            return m
        if not self.masked:
            if self.positioning:
                m[: self.n_cells] = True
            else:
                m[: len(self.ids)] = True
            return m
        if self.positioning:
            opts = self.cell_options()
            m[opts if opts else list(range(self.n_cells))] = True
        else:
            for u in self.look.allowed():
                m[self.slot_of[u]] = True
        return m

    # -- observation -----------------------------------------------------------------------
    def holder_ready(self):
        """The request and layer being placed, the UAV holding its input and when that input is ready."""
        req, j = self.current()
        route = self.routes[req.request_id]
        if not route:
            return req, j, req.source, req.offset_s
        return req, j, route[-1], self._ready

    def observation(self, mask: np.ndarray | None = None) -> np.ndarray:
        obs = np.zeros(obs_size(self.n_cells), dtype=np.float32)
        if self.done:
            return obs
        mask = self.mask() if mask is None else mask
        g = obs[:N_GLOBAL]
        per_uav = obs[N_GLOBAL:N_GLOBAL + MAX_UAVS * N_PER_UAV].reshape(MAX_UAVS, N_PER_UAV)
        per_cell = obs[N_GLOBAL + MAX_UAVS * N_PER_UAV:].reshape(self.n_cells, N_PER_CELL)
        g[6] = len(self.reqs) / 10.0
        g[7] = len(self.ids) / MAX_UAVS
        for k, u in enumerate(self.ids):
            per_uav[k, 0] = 1.0
            per_uav[k, 1] = self.e[u] / REF_MULTS_PER_S
        if self.positioning:
            g[0] = 1.0
            uav = self.ids[len(self.placed)]
            per_uav[self.slot_of[uav], 2] = 1.0
            per_cell[:] = self.cell_features(mask)
            g[2] = self.e[uav] / REF_MULTS_PER_S
            g[3] = len(self.placed) / len(self.ids)
            g[4] = self.source_share[uav]
            return obs
        self.layer_globals(g)
        per_uav[: len(self.ids), 2:] = self.uav_features(mask)
        return obs

    def layer_globals(self, g: np.ndarray) -> None:
        """g[1:6] while placing: placing flag, j/L, c_j share, request progress, offset / slot."""
        req, j, _, _ = self.holder_ready()
        g[1] = 1.0
        g[2] = j / self.L
        g[3] = self.profile.layers[j - 1].mults / self.profile.total_mults
        g[4] = (self.look.pos // self.L) / max(len(self.reqs), 1)
        g[5] = req.offset_s / self.state.scenario.slot_s

    def cell_features(self, mask: np.ndarray) -> np.ndarray:
        """Per cell while positioning: hot, taken, allowed, distance to the hot cells' centroid and
        to the placed UAVs' centroid (distances over the grid's diagonal)."""
        f = np.zeros((self.n_cells, N_PER_CELL), dtype=np.float32)
        f[:, 0] = self._hot
        f[:, 1] = self._taken
        f[:, 2] = mask[: self.n_cells]
        f[:, 3] = self._dist_hot
        if self.placed:
            pc = self.centers[list(self.placed.values())].mean(axis=0)
            f[:, 4] = np.hypot(*(self.centers - pc).T) / self.diag
        return f

    def uav_features(self, mask: np.ndarray) -> np.ndarray:
        """Per roster UAV (by id) for the next layer: holder, compute left / cap, memory left / budget,
        layer resident, allowed, and in units of ``scale``: finish of the layer there, finish of the
        request's rest there, queue ahead, transfer time from the holder (times clipped at 10).

        Worked out for all UAVs at once: :meth:`QueueTracker.starts` (the holder's radio, then the
        link; then the UAV's compute queue) and the cost model's ``transfer_s`` and ``compute_s``."""
        req, j, holder, ready = self.holder_ready()
        n_in = self.profile.in_bytes(j)
        c_j = self.profile.layers[j - 1].mults
        look, queues, ids = self.look, self.queues, self.ids
        n = len(ids)
        me = self.slot_of[holder]
        link = transfer_s(n_in, self.rate_row(holder))  # the cost model's own functions, over arrays
        link[me] = 0.0
        cpu_free = np.fromiter((queues.cpu_free[u] for u in ids), float, n)
        start = queues.starts(holder, ready, ids, link)
        out = np.zeros((n, N_PER_UAV - 2), dtype=np.float32)
        out[me, 0] = 1.0
        out[:, 1] = np.fromiter((look.cpu_left[u] for u in ids), float, n) / self._cap
        out[:, 2] = np.fromiter((look.mem_left[u] for u in ids), float, n) / self._memory
        out[:, 3] = [j in look.resident[u] for u in ids]
        out[:, 4] = mask[:n]
        out[:, 5] = np.minimum((start + compute_s(c_j, self._e) - ready) / self.scale, 10.0)
        out[:, 6] = np.minimum((start + compute_s(self.tail_mults[j - 1], self._e) - ready) / self.scale, 10.0)
        out[:, 7] = np.minimum(np.maximum(0.0, cpu_free - ready) / self.scale, 10.0)
        out[:, 8] = np.minimum(link / self.scale, 10.0)
        return out

    # -- transitions -----------------------------------------------------------------------
    def step(self, action: int) -> float:
        """Apply one action; returns the step's reward (see module docstring)."""
        action = int(action)
        self.steps += 1
        if self.positioning:
            uav = self.ids[len(self.placed)]
            ok = action in self.cell_options()
            if not ok and self.masked:
                opts = self.cell_options()
                action = opts[0] if opts else action
            self.step_ok += ok
            self.place_cell(uav, action if action < self.n_cells else self.start_cells[uav])
            return 0.0 if ok else -VIOLATION_PENALTY
        req, j, holder, ready = self.holder_ready()
        u = self.ids[action] if action < len(self.ids) else None
        ok = u is not None and self.look.ok(u)
        if not ok and (self.masked or u is None):
            u = self.look.allowed()[0] if u is None or self.masked else u
        self.step_ok += ok
        finish = self.queues.place(holder, ready, u, j, self.rates, self.e[u])
        self.take(u)
        self._ready = finish
        reward = -(finish - ready) / self.scale - (0.0 if ok else VIOLATION_PENALTY)
        if j == self.L:
            self.approx_total += finish - req.offset_s
        if self.done and self.rewarded:
            exact = sum(r.predicted_s for r in evaluate(self.state, self.plan()).requests.values())
            reward -= (exact - self.approx_total) / self.scale
        return float(reward)

    def place_cell(self, uav: int, cell: int) -> None:
        """UAV ``uav`` flies to ``cell`` for the slot (as chosen: checking is the caller's)."""
        self.placed[uav] = cell
        self._taken[cell] = 1.0
        if not self.positioning:
            self._rates = None
            self._rate_rows = {}

    def take(self, u: int) -> None:
        """The current layer runs on UAV ``u``: commit it to the look-ahead and the route."""
        req, _ = self.current()
        self.look.take_next(u)
        self.routes[req.request_id].append(u)

    def positions(self) -> dict[int, int]:
        """Each UAV's cell: where it was placed, or where the slot started for one not placed yet."""
        return {u: self.placed.get(u, self.start_cells[u]) for u in self.ids}

    def plan(self) -> SlotPlan:
        return SlotPlan(self.positions(), {rid: tuple(r) for rid, r in self.routes.items()})
