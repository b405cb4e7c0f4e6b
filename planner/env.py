"""Gymnasium environments for the paper's MDP (``splitinfer/Paper-v0``) and the per-layer one
(``splitinfer/Layer-v0``), both with ``action_masks()`` for sb3-contrib's MaskablePPO.

Importing this module registers both ids; ``gymnasium.make("splitinfer/Layer-v0", net="alexnet")``.
An episode is one time slot: a random slot of the scenario (:func:`planner.episodes.sample_slot`:
random hot cells, start cells covering them, Poisson request count with the scenario's mean and
uniform arrival offsets; lowered until the slot fits the caps, so a violation-free plan exists).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splitinfer.channel import transfer_s
from splitinfer.config import Scenario, resolve_scenario
from splitinfer.latency import compute_s
from splitinfer.plan import SlotPlan, evaluate, in_fifo_order

from planner.episodes import sample_slot
from planner.formation import allowed_cells
from planner.resources import Lookahead
from planner.session import MAX_UAVS, SlotSession, n_actions, obs_size

OBS_BOUND = 10.0


def _scenario(scenario: Scenario | None, net: str, uavs: int) -> Scenario:
    return scenario if scenario is not None else resolve_scenario(overrides={"net": net, "uavs": uavs})


class LayerEnv(gym.Env):
    """One decision per UAV cell, then one per layer: the cleaner formulation (``splitinfer/Layer-v0``).

    Why: the paper's MDP asks N yes/no questions to place one layer, so one choice is spread
    over N steps with rewards that only appear after the last; and it observes only the current
    UAV's resources. Here every step is one real choice made with every UAV in view.

    **Episode**: one slot. Steps 1..N: the next UAV of the roster (by id) picks its cell for the
    slot (positions once per slot, as the runtime flies them). Then, for each request in arrival
    order and each layer j = 1..L: pick the UAV that runs layer j. Ends after the last layer.

    **Action space**: ``Discrete(max(C, 8))`` (C = cells): a cell index while positioning, a
    roster slot (UAVs sorted by id, at most 8) while placing.

    **Observation** (``Box(-10, 10)``, float32), 8 + 8*11 + 5*C values:

    | part | content |
    |---|---|
    | global (8) | positioning flag, placing flag, j/L (or the UAV's speed), c_j share, request progress (or the UAV's share of sources), offset/slot, requests/10, roster/8 |
    | per UAV slot (8 x 11) | present, e_i/560e6, holder (or: UAV being positioned), compute left / cap, memory left / budget, layer j resident, allowed, and, in units of one request on the fastest device: finish of layer j there, finish of the request's rest there, queue ahead, transfer time from the holder |
    | per cell (C x 5) | hot, taken, allowed, distance to the hot cells' centroid, distance to the placed UAVs' centroid (positioning only) |

    UAVs beyond the roster read as absent (zeros), so a policy serves rosters of 1..8 UAVs
    (UAVs joining and leaving, as in the paper's Fig. 19).

    **Reward**: minus the latency each step adds (FIFO queues as in
    :func:`splitinfer.latency.simulate`, requests in arrival order), in units of ``scale`` = one
    request's compute on the fastest UAV; the last step adds the exact correction, so an
    episode's return is ``-sum(predicted_s) / scale`` from :func:`splitinfer.plan.evaluate`, the
    latency the runtime measures. Unmasked, a step that breaks a constraint (cell taken, hot cell
    left uncoverable, memory/compute cap including look-ahead) costs 1 more and is executed as
    chosen (or, for a roster slot that does not exist, on the first allowed UAV).

    **Masks** (``action_masks()``, one flat bool vector): cells that keep one UAV per cell, the
    mobility limit, and hot-cell coverage reachable (bipartite matching); UAVs that keep the
    rest of the slot packable within memory and compute (:class:`planner.resources.Lookahead`).
    With masks no violation can be reached.

    **Version history**: v0, first release.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, net: str = "lenet", uavs: int = 5, masked: bool = True,
                 roster: tuple[int, int] | None = None) -> None:
        self.scenario = _scenario(scenario, net, uavs)
        if max(self.scenario.uavs, (roster or (0, 0))[1]) > MAX_UAVS:
            from splitinfer.errors import UserError

            raise UserError(f"the learned formulation holds at most {MAX_UAVS} UAVs")
        self.masked = masked
        self.roster = roster
        n_cells = self.scenario.grid.rows * self.scenario.grid.cols
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(obs_size(n_cells),), dtype=np.float32)
        self.action_space = spaces.Discrete(n_actions(n_cells))
        self.session: SlotSession | None = None

    def _obs(self) -> np.ndarray:
        return np.clip(self.session.observation(), -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        state = sample_slot(self.scenario, self.np_random, roster=self.roster)
        self.session = SlotSession(state, masked=self.masked)
        return self._obs(), {}

    def step(self, action):
        reward = self.session.step(int(action))
        done = self.session.done
        info = {}
        if done:
            info = {"steps_ok": self.session.step_ok, "steps": self.session.steps}
        return self._obs(), float(reward), bool(done), False, info

    def action_masks(self) -> np.ndarray:
        return self.session.mask()

    def plan(self) -> SlotPlan:
        return self.session.plan()


class PaperEnv(gym.Env):
    """The paper's MDP (§III-C, eqs. 13-15, Algorithm 1) as written, for comparison (``splitinfer/Paper-v0``).

    **Episode**: one slot, ``R x L x N`` steps: for each request, each layer j, each UAV i (by id)
    one step. (The paper's episode is one request; a slot's requests share the caps, so the
    episode spans them.)

    **Action**: ``MultiDiscrete([2, C])`` = [allocate layer j to UAV i or not, cell to move UAV i
    to]. The cell part takes effect in the slot's first layer sweep (request 1, layer 1), which
    sets the formation for the slot; later it is ignored (masked to the UAV's current cell).

    **Observation** (``Box(0, 1)``, 4 + 2C values): j/L, i/N, UAV i's memory left / budget,
    its compute left / cap, UAV positions one-hot over the grid, hot cells one-hot.

    **Reward** (eqs. 13-15): ``Cons1 * Cons2 * Cons3`` (1 when the step keeps one UAV per
    layer, one UAV per cell, memory and compute), minus, on the allocating step, the layer's
    latency (transfer from the UAV holding the activation, eq. 9/11, plus c_j / e_i, eq. 10) in
    units of one request's compute on the fastest UAV, plus, in the positioning sweep,
    ``R_Omega = S_f / (1 + uncovered hot cells)`` when UAV i sits on a hot cell (Algorithm 1's
    "UAV(i) not in Omega" reads inverted; this rewards coverage, as the text says). A layer that
    no UAV takes runs on the holder and counts as a violation.

    **Masks**: allocate only where the look-ahead allows and only once per layer; "not
    allocate" is masked out for the last UAV that can still take the layer; cells as in
    :class:`LayerEnv`. MaskablePPO needs the factorised form, which these are.

    **Version history**: v0, first release.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, net: str = "lenet", uavs: int = 5, masked: bool = False,
                 s_f: float = 1.0) -> None:
        self.scenario = _scenario(scenario, net, uavs)
        self.masked = masked
        self.s_f = s_f
        self.n_cells = self.scenario.grid.rows * self.scenario.grid.cols
        self.observation_space = spaces.Box(0.0, 1.0, shape=(4 + 2 * self.n_cells,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([2, self.n_cells])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = sample_slot(self.scenario, self.np_random)
        s = self.state
        self.ids = sorted(s.uav_ids)
        self.reqs = in_fifo_order(s.requests)
        self.L = s.profile.n_layers
        self.look = Lookahead(s, len(self.reqs))
        self.cells = s.positions()
        self.placed: dict[int, int] = {}
        self.routes = {r.request_id: [] for r in self.reqs}
        self.t = 0  # step index within the episode
        self.chosen: int | None = None  # UAV that took the current layer
        self.e = s.mults_per_s()
        self.scale = s.latency_scale()
        self.rate = None
        return self._obs(), {}

    # position in the episode
    def _where(self):
        n = len(self.ids)
        r, rest = divmod(self.t, self.L * n)
        j, i = divmod(rest, n)
        return r, j + 1, i

    def _positioning(self) -> bool:
        return self.t < len(self.ids)

    def _obs(self) -> np.ndarray:
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        if self.t >= len(self.reqs) * self.L * len(self.ids):
            return obs
        _, j, i = self._where()
        u = self.ids[i]
        obs[0] = j / self.L
        obs[1] = i / len(self.ids)
        obs[2] = np.clip(self.look.mem_left[u] / self.state.kind(u).memory_bytes, 0, 1)
        obs[3] = np.clip(self.look.cpu_left[u] / self.state.compute_cap(u), 0, 1)
        for c in {**self.cells, **self.placed}.values():
            obs[4 + c] = 1.0
        for h in self.state.hot_cells:
            obs[4 + self.n_cells + h] = 1.0
        return obs

    def _later_can_take(self, i: int) -> bool:
        return any(self.look.ok(u) for u in self.ids[i + 1:])

    def action_masks(self) -> np.ndarray:
        m = np.zeros(2 + self.n_cells, dtype=bool)
        if self.t >= len(self.reqs) * self.L * len(self.ids):
            m[[0, 2]] = True
            return m
        _, j, i = self._where()
        u = self.ids[i]
        if not self.masked:
            m[:] = True
            return m
        if self.chosen is not None:
            m[0] = True
        else:
            later = self._later_can_take(i)
            now = self.look.ok(u)
            m[0] = later or not now
            m[1] = now or not later
        if self._positioning():
            cells = allowed_cells(self.state, self.placed, u)
            m[[2 + c for c in (cells or [self.cells[u]])]] = True
        else:
            m[2 + {**self.cells, **self.placed}[u]] = True
        return m

    def step(self, action):
        alloc, cell = int(action[0]), int(action[1])
        r, j, i = self._where()
        u = self.ids[i]
        req = self.reqs[r]
        route = self.routes[req.request_id]
        reward = 0.0
        cons2 = True
        hot_bonus = 0.0
        if self._positioning():
            cons2 = cell in allowed_cells(self.state, self.placed, u)
            self.placed[u] = cell
            if cell in self.state.hot_cells:
                uncovered = sum(h not in self.placed.values() for h in self.state.hot_cells)
                hot_bonus = self.s_f / (1 + uncovered)
            if len(self.placed) == len(self.ids):
                self.cells = dict(self.placed)
        cons3 = True
        cons1 = True
        if alloc:
            if self.chosen is not None:
                cons1 = False
            else:
                cons3 = self.look.ok(u)
                self.chosen = u
                holder = route[-1] if route else req.source
                lat = compute_s(self.state.profile.layers[j - 1].mults, self.e[u])  # c_j / e_i (eq. 10)
                if holder != u:  # K_{j-1} / rho (eqs. 9, 11)
                    lat += transfer_s(self.state.profile.in_bytes(j), self._rate(holder, u))
                reward -= lat / self.scale
        last = i == len(self.ids) - 1
        if last and self.chosen is None:
            cons1 = False
        reward += float(cons1 and cons2 and cons3) + hot_bonus
        if last:
            take = self.chosen if self.chosen is not None else (route[-1] if route else req.source)
            self.look.take_next(take)
            route.append(take)
            self.chosen = None
        self.t += 1
        done = self.t >= len(self.reqs) * self.L * len(self.ids)
        return self._obs(), float(reward), bool(done), False, {}

    def _rate(self, a: int, b: int) -> float:
        from splitinfer.plan import rate_fn

        pos = {**self.cells, **self.placed}
        return rate_fn(self.state, pos)(a, b)

    def plan(self) -> SlotPlan:
        return SlotPlan({**self.cells, **self.placed}, {k: tuple(v) for k, v in self.routes.items()})

    def cost(self):
        return evaluate(self.state, self.plan())


def register() -> None:
    for env_id, cls in (("splitinfer/Layer-v0", LayerEnv), ("splitinfer/Paper-v0", PaperEnv)):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=f"planner.env:{cls.__name__}")


register()
