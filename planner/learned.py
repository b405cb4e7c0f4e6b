"""``ppo`` and ``a2c``: trained policies making every decision of the slot.

The planner runs a :class:`~planner.session.SlotSession` on the runtime's state: one cell per
UAV, then one UAV per layer of every request, each chosen by the trained actor (numpy forward
of the 2x64 MLP, argmax over the actions the masks allow; :mod:`planner.policy_io`). The policy
comes from ``policy=PATH`` (a run folder or ``.npz``) or from the bundled policies; one trained
for another scenario is refused with a one-line error saying what differs.
"""
from __future__ import annotations

import time
from pathlib import Path

from splitinfer.errors import UserError
from splitinfer.plan import SlotPlan, SwarmState

from planner import policy_io
from planner.base import Planner
from planner.session import SlotSession


class LearnedPlanner(Planner):
    algo = "ppo"

    def __init__(self, scenario, seed=None, policy: str | Path | None = None, masked: bool = True) -> None:
        super().__init__(scenario, seed)
        self.masked = masked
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
        return plan


class PPOPlanner(LearnedPlanner):
    name = "ppo"
    algo = "ppo"


class A2CPlanner(LearnedPlanner):
    name = "a2c"
    algo = "a2c"
