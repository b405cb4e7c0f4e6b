"""``ppo`` and ``a2c``: trained policies making every decision of the slot.

The planner runs a :class:`~planner.session.SlotSession` on the runtime's state: one cell per
UAV, then one UAV per layer of every request, each chosen by the trained actor (numpy forward
of the 2x64 MLP, argmax over the actions the masks allow; :mod:`planner.policy_io`). The policy
comes from ``policy=PATH`` (a run folder or ``.npz``) or from the bundled policies; one trained
for another scenario is refused with a one-line error saying what differs.

With ``polish=True`` (the default, ``ppo``/``a2c``) the policy's finished plan is then polished by
the queue-aware local search that ``static`` and ``optimal`` also use (:func:`planner.search.polish`):
positions kept, layers moved only where that lowers the slot's FIFO-queued total and keeps every
cap, within ``polish_s`` (default :func:`default_polish_s`: a fifth of the slot, at most 2 s,
the budget ``static``'s search gets; on VGG16 a 0.5 s cap bound under load and made results
depend on the machine).
``ppo-raw``/``a2c-raw`` serve the policy's own plan. ``info``: ``per_layer_s`` (the policy's time
per decision, polish excluded), ``polish_s`` and ``polish_gain``.
"""
from __future__ import annotations

import time
from pathlib import Path

from splitinfer.errors import UserError
from splitinfer.plan import SlotPlan, SwarmState

from planner import policy_io
from planner.base import Planner
from planner.search import polish as polish_plan
from planner.session import SlotSession

POLISH_SHARE = 0.2  # of the slot length: the policy's own steps and the rest of the runtime keep the rest
POLISH_MAX_S = 2.0  # the same search budget static and optimal get (OptimalPlanner.search_s)


def default_polish_s(slot_s: float) -> float:
    """The polish deadline for a slot: a share of it, so planning never eats the slot."""
    return min(POLISH_MAX_S, POLISH_SHARE * slot_s)


class LearnedPlanner(Planner):
    algo = "ppo"
    polish = True

    def __init__(self, scenario, seed=None, policy: str | Path | None = None, masked: bool = True,
                 polish: bool | None = None, polish_s: float | None = None) -> None:
        super().__init__(scenario, seed)
        self.masked = masked
        if polish is not None:
            self.polish = polish
        if polish_s is not None and not polish_s >= 0:
            raise UserError(f"polish time must be >= 0 s, got {polish_s}")
        self.polish_s = default_polish_s(scenario.slot_s) if polish_s is None else polish_s
        wanted = policy_io.signature(scenario)
        if policy is None:
            path = policy_io.POLICY_DIR / policy_io.bundled_name(self.algo, wanted)
            if not path.is_file():
                raise UserError(f"no bundled {self.algo} policy for {scenario.net} with {scenario.uavs} UAVs; "
                                f"train one: splitinfer train --net {scenario.net} --uavs {scenario.uavs} "
                                f"--planner {self.algo}, then pass --policy RUN_DIR")
        else:
            path = Path(policy)
            if path.is_dir():
                path = path / "policy.npz"
        self.policy = policy_io.load(path)
        diff = policy_io.mismatch(self.policy.signature, wanted)
        if diff:
            raise UserError(f"policy {path.name} was trained for another scenario: " + "; ".join(diff))
        self.path = path

    def decide(self, state: SwarmState) -> SlotPlan:
        session = SlotSession(state, masked=self.masked)
        t0 = time.perf_counter()
        while not session.done:
            mask = session.mask()
            session.step(self.policy.act(session.observation(mask), mask))
        plan = session.plan()
        steps = max(session.steps, 1)
        plan.info = {"per_layer_s": (time.perf_counter() - t0) / steps, "policy": self.path.name,
                     "steps_ok": session.step_ok, "steps": session.steps}
        if self.polish:
            plan, extra = polish_plan(state, plan, self.polish_s)
            plan.info.update(extra)
        return plan


class PPOPlanner(LearnedPlanner):
    name = "ppo"
    algo = "ppo"


class A2CPlanner(LearnedPlanner):
    name = "a2c"
    algo = "a2c"


class PPORawPlanner(PPOPlanner):
    """The masked PPO policy's own plan, no polish."""

    name = "ppo-raw"
    polish = False


class A2CRawPlanner(A2CPlanner):
    name = "a2c-raw"
    polish = False
