"""The per-layer Gymnasium environment (``splitinfer/Layer-v0``; the paper's MDP is
``splitinfer/Paper-v0``, :mod:`planner.training.paper_env`), both with ``action_masks()`` for
sb3-contrib's MaskablePPO, both walking one :class:`planner.policy.session.SlotSession`.

Importing :mod:`planner.training.registration` registers both ids;
``gymnasium.make("splitinfer/Layer-v0", net="alexnet")``.
An episode is one time slot: a random slot of the scenario (:func:`planner.evaluation.episodes.sample_slot`:
random hot cells, start cells covering them, Poisson request count with the scenario's mean and
uniform arrival offsets; lowered until the slot fits the caps, so a violation-free plan exists).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splitinfer.core.config import Scenario
from splitinfer.core.plan import SlotPlan

from planner.evaluation.episodes import sample_slot, scenario_or_default, workload_slot
from planner.policy.session import MAX_UAVS, SlotSession, n_actions, obs_size
from planner.policy.views import VIEWS

OBS_BOUND = 10.0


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
    (UAVs joining and leaving, as in the paper's Fig. 19). ``view="future"`` appends
    :func:`planner.policy.views.future_features` (the observation of the ``mlp-future`` policies),
    ``view="sim"`` also :func:`planner.policy.views.sim_features`;
    ``slots="workload"`` draws slots as ``splitinfer plan`` plays them
    (:func:`~planner.evaluation.episodes.workload_slot`, seeds far from the tables') instead of random ones.

    **Reward**: minus the latency each step adds (FIFO queues as in
    :func:`splitinfer.core.latency.simulate`, requests in arrival order), in units of ``scale`` = one
    request's compute on the fastest UAV; the last step adds the exact correction, so an
    episode's return is ``-sum(predicted_s) / scale`` from :func:`splitinfer.core.plan.evaluate`, the
    latency the runtime measures. Unmasked, a step that breaks a constraint (cell taken, hot cell
    left uncoverable, memory/compute cap including look-ahead) costs 1 more and is executed as
    chosen (or, for a roster slot that does not exist, on the first allowed UAV).

    **Masks** (``action_masks()``, one flat bool vector): cells that keep one UAV per cell, the
    mobility limit, and hot-cell coverage reachable (bipartite matching); UAVs that keep the
    rest of the slot packable within memory and compute (:class:`planner.solvers.resources.Lookahead`).
    With masks no violation can be reached.

    **Version history**: v0, first release.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, net: str = "lenet", uavs: int = 5, masked: bool = True,
                 roster: tuple[int, int] | None = None, view: str = "plain", slots: str = "random") -> None:
        self.scenario = scenario_or_default(scenario, net, uavs)
        if max(self.scenario.uavs, (roster or (0, 0))[1]) > MAX_UAVS:
            from splitinfer.core.errors import UserError

            raise UserError(f"the learned formulation holds at most {MAX_UAVS} UAVs")
        self.masked = masked
        self.roster = roster
        self.view = VIEWS[view]
        self.slots = slots
        n_cells = self.scenario.grid.rows * self.scenario.grid.cols
        n_obs = obs_size(n_cells) + self.view.extra
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n_obs,), dtype=np.float32)
        self.action_space = spaces.Discrete(n_actions(n_cells))
        self.session: SlotSession | None = None

    def _obs(self) -> np.ndarray:
        obs = self.view.observe(self.session, self.session.mask())
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.slots == "workload":
            state = workload_slot(self.scenario, self.np_random)
        else:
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
