"""The paper's MDP as a Gymnasium environment (``splitinfer/Paper-v0``), for comparison.

It walks the same :class:`planner.policy.session.SlotSession` the per-layer env (:mod:`planner.training.layer_env`)
and the learned planners use: the session holds the slot (requests in FIFO order, positions,
routes, the look-ahead over memory and compute, the latency scale) and gives the plan; this
module only adds the paper's step order, observation, reward and masks.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splitinfer.core.channel import transfer_s
from splitinfer.core.config import Scenario
from splitinfer.core.latency import compute_s
from splitinfer.core.plan import SlotPlan, evaluate, rate_fn

from planner.evaluation.episodes import sample_slot, scenario_or_default
from planner.policy.session import SlotSession
from planner.solvers.formations import allowed_cells


#: the constraint term of the reward: the paper's per legal step, or ours per legal request or layer
REWARDS = ("paper", "request", "layer")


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
    The step's ``info["qos"]`` is its R_Omega term alone, so the QoS reward's own convergence
    (the paper's Fig. 15) can be followed.

    **Masks**: allocate only where the look-ahead allows and only once per layer; "not
    allocate" is masked out for the last UAV that can still take the layer; cells as in
    :class:`planner.training.layer_env.LayerEnv`. MaskablePPO needs the factorised form, which these are.

    **Reward per legal request** (``reward="request"``, ours, not the paper's): a request earns
    its ``L x N`` steps' worth of the ``Cons1 * Cons2 * Cons3`` term (what the paper pays it when
    all are legal) only if every one of its steps and every positioning step of the slot's
    formation kept the constraints, and nothing otherwise. It is paid as it goes, +1 per legal
    step as in the paper, and the request's first illegal step takes back what the request was
    paid so far; after it, and in every request after an illegal formation, the term pays nothing.
    So the credit lands on the step that broke the request. The latency and QoS terms are the
    paper's. A policy that breaks every request earns no constraint reward at all, where the
    paper's reward pays most of its steps. ``reward="layer"`` (ours) is the same with the layer
    (its ``N`` steps) as the unit: a layer is paid ``N`` only if it went to exactly one UAV that
    fits (the slot's first layer also needs its positioning steps legal); a later layer does not
    wait on the formation. The last step's ``info`` gives the paper's own check per layer
    (``legal_layers``: the fraction of layers all of whose steps kept Cons1-3) and of the
    formation (``legal_formation``), whatever the reward. ``observe_taken`` (ours) adds one value to the observation:
    whether a UAV has already taken the current layer (the paper's state does not say, so an
    agent cannot tell a second allocation of a layer from the first).

    **Version history**: v0, first release.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, net: str = "lenet", uavs: int = 5, masked: bool = False,
                 s_f: float = 1.0, reward: str = "paper", observe_taken: bool = False) -> None:
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.scenario = scenario_or_default(scenario, net, uavs)
        self.masked = masked
        self.s_f = s_f
        self.reward = reward
        self.observe_taken = observe_taken
        self.n_cells = self.scenario.grid.rows * self.scenario.grid.cols
        self.observation_space = spaces.Box(0.0, 1.0, shape=(4 + 2 * self.n_cells + observe_taken,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([2, self.n_cells])
        self.session: SlotSession | None = None

    @property
    def state(self):
        return self.session.state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.session = SlotSession(sample_slot(self.scenario, self.np_random), masked=self.masked, max_uavs=None)
        self.t = 0  # step index within the episode
        self.chosen: int | None = None  # UAV that took the current layer
        self.formation_ok = True  # every positioning step so far kept Cons2
        self.request_ok = True  # every step of the current request (or layer) so far kept the constraints
        self.paid = 0.0  # constraint reward paid to the current request (or layer) so far
        self.layer_ok = True  # every step of the current layer so far kept Cons1-3
        self.legal_layers = 0  # layers all of whose N steps kept Cons1-3
        return self._obs(), {}

    # position in the episode
    def _where(self):
        n = len(self.session.ids)
        r, rest = divmod(self.t, self.session.L * n)
        j, i = divmod(rest, n)
        return r, j + 1, i

    def _positioning(self) -> bool:
        return self.t < len(self.session.ids)

    def _n_steps(self) -> int:
        ses = self.session
        return len(ses.reqs) * ses.L * len(ses.ids)

    def _obs(self) -> np.ndarray:
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        if self.t >= self._n_steps():
            return obs
        ses = self.session
        _, j, i = self._where()
        u = ses.ids[i]
        obs[0] = j / ses.L
        obs[1] = i / len(ses.ids)
        obs[2] = np.clip(ses.look.mem_left[u] / self.state.kind(u).memory_bytes, 0, 1)
        obs[3] = np.clip(ses.look.cpu_left[u] / self.state.compute_cap(u), 0, 1)
        for c in ses.positions().values():
            obs[4 + c] = 1.0
        for h in self.state.hot_cells:
            obs[4 + self.n_cells + h] = 1.0
        if self.observe_taken:
            obs[-1] = float(self.chosen is not None)
        return obs

    def _later_can_take(self, i: int) -> bool:
        return any(self.session.look.ok(u) for u in self.session.ids[i + 1:])

    def action_masks(self) -> np.ndarray:
        m = np.zeros(2 + self.n_cells, dtype=bool)
        if self.t >= self._n_steps():
            m[[0, 2]] = True
            return m
        ses = self.session
        _, j, i = self._where()
        u = ses.ids[i]
        if not self.masked:
            m[:] = True
            return m
        if self.chosen is not None:
            m[0] = True
        else:
            later = self._later_can_take(i)
            now = ses.look.ok(u)
            m[0] = later or not now
            m[1] = now or not later
        if self._positioning():
            cells = allowed_cells(self.state, ses.placed, u)
            m[[2 + c for c in (cells or [ses.positions()[u]])]] = True
        else:
            m[2 + ses.positions()[u]] = True
        return m

    def step(self, action):
        alloc, cell = int(action[0]), int(action[1])
        ses = self.session
        r, j, i = self._where()
        u = ses.ids[i]
        req = ses.reqs[r]
        route = ses.routes[req.request_id]
        reward = 0.0
        cons2 = True
        hot_bonus = 0.0
        if self._positioning():
            cons2 = cell in allowed_cells(self.state, ses.placed, u)
            ses.place_cell(u, cell)
            if cell in self.state.hot_cells:
                uncovered = sum(h not in ses.placed.values() for h in self.state.hot_cells)
                hot_bonus = self.s_f / (1 + uncovered)
        cons3 = True
        cons1 = True
        if alloc:
            if self.chosen is not None:
                cons1 = False
            else:
                cons3 = ses.look.ok(u)
                self.chosen = u
                holder = route[-1] if route else req.source
                lat = compute_s(self.state.profile.layers[j - 1].mults, ses.e[u])  # c_j / e_i (eq. 10)
                if holder != u:  # K_{j-1} / rho (eqs. 9, 11)
                    lat += transfer_s(self.state.profile.in_bytes(j), self._rate(holder, u))
                reward -= lat / ses.scale
        last = i == len(ses.ids) - 1
        if last and self.chosen is None:
            cons1 = False
        legal = cons1 and cons2 and cons3
        self.layer_ok &= legal
        if self.reward == "paper":
            reward += float(legal)
        else:
            reward += self._unit_term(legal, cons2, last and (self.reward == "layer" or j == ses.L))
        self.formation_ok &= cons2
        reward += hot_bonus
        if last:
            ses.take(self.chosen if self.chosen is not None else (route[-1] if route else req.source))
            self.chosen = None
            self.legal_layers += self.layer_ok
            self.layer_ok = True
        self.t += 1
        done = self.t >= self._n_steps()
        info = {"qos": hot_bonus}  # R_Omega alone (Fig. 15)
        if done:  # the paper's own constraint check, per layer and for the formation
            info.update(legal_layers=self.legal_layers / (len(ses.reqs) * ses.L), legal_formation=self.formation_ok)
        return self._obs(), float(reward), bool(done), False, info

    def _unit_term(self, legal: bool, cons2: bool, unit_done: bool) -> float:
        """The reward-per-legal-request (or layer) term of one step (see the class): +1 while the
        unit and the formation are legal, minus what the unit was paid on the step that breaks it."""
        gate = self.reward == "request"  # a later request needs the slot's formation legal; a later layer does not
        was_ok = self.request_ok and (self.formation_ok or not gate)
        self.request_ok &= legal
        if self.request_ok and ((self.formation_ok and cons2) or not gate):
            term = 1.0
            self.paid += 1.0
        else:
            term = -self.paid if was_ok else 0.0
            self.paid = 0.0
        if unit_done:
            self.request_ok, self.paid = True, 0.0
        return term

    def _rate(self, a: int, b: int) -> float:
        """The link rate at the positions so far (the slot's start cells for UAVs not yet placed)."""
        return rate_fn(self.state, self.session.positions())(a, b)

    def plan(self) -> SlotPlan:
        return self.session.plan()

    def cost(self):
        return evaluate(self.state, self.plan())
