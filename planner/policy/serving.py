"""A trained policy serving a slot: which policy serves a scenario (:func:`resolve`), and the policy
making every decision of a slot through a :class:`~planner.policy.session.SlotSession` (:func:`run_policy`).
"""
from __future__ import annotations

from pathlib import Path

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError
from splitinfer.core.plan import SwarmState

from planner.policy.any_swarm import uncovered
from planner.policy.files import (POLICY_DIR, any_swarm_path, bundled_name, is_any_swarm, load, load_any_swarm,
                                  mismatch, signature)
from planner.policy.sb3_zip import is_zip, load_zip
from planner.solvers.scoring import QueuedScorer


def find_bundled(algo: str, scenario: Scenario) -> Path | None:
    """The bundled policy that serves this scenario (:func:`resolve`), if any."""
    try:
        return resolve(algo, scenario)[0]
    except UserError:
        return None


def _checked(path: Path, scenario: Scenario):
    """The policy in ``path`` (either format: the per-scenario MLP or the any-swarm scorer, which a
    per-scenario file may also hold) and why it does not fit ``scenario``."""
    if path.is_file() and is_any_swarm(path):
        loaded = load_any_swarm(path)
        return loaded, uncovered(loaded.header, scenario)
    loaded = load(path)
    return loaded, mismatch(loaded.signature, signature(scenario))


def resolve(algo: str, scenario: Scenario, policy: str | Path | None = None):
    """The policy ``algo`` serves ``scenario`` with, loaded and checked: the one given (a run folder,
    its ``.npz``, or a stable-baselines3 ``model.zip``: :mod:`planner.policy.sb3_zip`), else the
    bundled policy trained for exactly this scenario, else the bundled any-swarm policy of the net
    (:mod:`planner.policy.any_swarm`) where its range covers the scenario. ``(path, policy)``, or a
    one-line UserError saying what is missing or differs."""
    if policy is not None:
        path = Path(policy)
        if path.is_dir():
            path = path / "policy.npz"
        if is_zip(path):  # trained with stable-baselines3's own API: checked by its spaces
            return path, load_zip(path, scenario, signature(scenario))
        loaded, diff = _checked(path, scenario)
        if diff:
            raise UserError(f"policy {path.name} was trained for another scenario: " + "; ".join(diff))
        return path, loaded
    why = []  # per bundled file: why it does not serve this scenario
    path = POLICY_DIR / bundled_name(algo, signature(scenario))
    if path.is_file():
        loaded, diff = _checked(path, scenario)
        if not diff:
            return path, loaded
        why.append(f"{path.name} was trained for {', '.join(diff)}")
    any_path = any_swarm_path(algo, scenario.net)
    if any_path.is_file():
        loaded = load_any_swarm(any_path)
        diff = uncovered(loaded.header, scenario)
        if not diff:
            return any_path, loaded
        why.append(f"{any_path.name}: {', '.join(diff)}")
    else:
        why.append(f"no any-swarm {algo} policy {any_path.name} is bundled")
    raise UserError(f"no bundled {algo} policy fits this scenario ({' and '.join(why)}); "
                    f"train one: splitinfer train --net {scenario.net} --uavs {scenario.uavs} "
                    f"--planner {algo}, then pass --policy RUN_DIR")


def run_policy(policy, state: SwarmState, masked: bool = True):
    """The finished session of ``policy`` making every decision of ``state``'s slot (its own plan: ``.plan()``)."""
    view = policy.view
    session = view.new_session(state, masked=masked, rewarded=False)
    while not session.done:
        mask = view.mask(session)
        session.step(policy.act(view.observe(session, mask), mask))
    return session


def served_total(policy, state: SwarmState) -> float:
    """Total queued latency of ``policy``'s own plan of ``state`` (no search), as the planners score it."""
    plan = run_policy(policy, state).plan()
    return QueuedScorer(state, plan.positions).total(plan.routes)
