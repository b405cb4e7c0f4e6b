"""``ppo``, ``imitation`` and ``a2c``: trained policies making every decision of the slot.

Named for what trained them: ``ppo`` serves a policy with PPO steps (the bundled ``ppo-*.npz``),
``imitation`` one trained by imitating the search alone (behaviour cloning or DAgger, no PPO
steps: ``imitation-*.npz``), ``a2c`` one with A2C steps. :func:`planner.policy.files.trained_by`
says how each file was trained, and every table that names the planner prints it.

The planner runs a :class:`~planner.policy.session.SlotSession` on the runtime's state: one cell
per UAV, then one UAV per layer of every request, each chosen by the trained actor (numpy forward
pass, argmax over the actions the masks allow; :mod:`planner.policy.networks`). The policy comes
from ``policy=PATH`` (a run folder or ``.npz``) or from the bundled policies
(:func:`planner.policy.serving.resolve`); one trained for another scenario is refused with a
one-line error saying what differs.

With ``polish=True`` (the default, ``ppo``/``a2c``) the policy's finished plan is then polished by
the queue-aware local search every ``+search`` planner and ``search`` also use
(:func:`planner.solvers.local_search.polish`): positions kept, layers moved only where that
lowers the slot's FIFO-queued total and keeps every cap, within ``polish_moves`` evaluated moves
(default :data:`planner.solvers.budgets.SEARCH_MOVES`, the budget every planner's search gets; a
count, not seconds, so seeded results do not depend on the machine's load).
``ppo-raw``/``imitation-raw``/``a2c-raw`` serve the policy's own plan. ``info``: ``per_layer_s`` (the policy's time
per decision, polish excluded), ``polish_s`` and ``polish_gain``.
"""
from __future__ import annotations

import time
from pathlib import Path

from splitinfer.core.errors import UserError
from splitinfer.core.plan import SlotPlan, SwarmState

from planner.planners.base import Planner
from planner.policy.serving import resolve, run_policy
from planner.solvers.budgets import SEARCH_MOVES
from planner.solvers.local_search import polish as polish_plan


class LearnedPlanner(Planner):
    algo = "ppo"
    polish = True

    def __init__(self, scenario, seed=None, policy: str | Path | None = None, masked: bool = True,
                 polish: bool | None = None, polish_moves: int = SEARCH_MOVES) -> None:
        super().__init__(scenario, seed)
        self.masked = masked
        if polish is not None:
            self.polish = polish
        if not (isinstance(polish_moves, int) and polish_moves >= 0):
            raise UserError(f"the polish budget must be a whole number of moves >= 0, got {polish_moves}")
        self.polish_moves = polish_moves
        self.path, self.policy = resolve(self.algo, scenario, policy)

    def decide(self, state: SwarmState) -> SlotPlan:
        t0 = time.perf_counter()
        session = run_policy(self.policy, state, self.masked)
        plan = session.plan()
        steps = max(session.steps, 1)
        plan.info = {"per_layer_s": (time.perf_counter() - t0) / steps, "policy": self.path.name,
                     "steps_ok": session.step_ok, "steps": session.steps}
        if self.polish:
            plan, extra = polish_plan(state, plan, self.polish_moves)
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


class ImitationPlanner(LearnedPlanner):
    name = "imitation"
    algo = "imitation"


class ImitationRawPlanner(ImitationPlanner):
    """The imitation policy's own plan, no polish."""

    name = "imitation-raw"
    polish = False


class A2CRawPlanner(A2CPlanner):
    name = "a2c-raw"
    polish = False
