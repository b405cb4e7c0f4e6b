"""Planners by name, and the check that a list of them can plan a scenario before any work starts.

``PLANNERS`` maps each ``--planner`` name to its class (modules load on first use). A planner
that uses the shared queue-aware search has a twin without it, with the same move budget
(:data:`planner.solvers.budgets.SEARCH_MOVES`): ``greedy`` / ``greedy+search``, ``random`` /
``random+search``, ``static`` / ``static+search``, ``ppo`` / ``ppo-raw``, ``imitation`` /
``imitation-raw``, ``a2c`` / ``a2c-raw``; ``greedy-placed`` is greedy with the queues booked in
placement order, shown beside the repaired ``greedy``. Learned planners are named for what
trained their policy: ``ppo`` has PPO steps, ``imitation`` imitated the search alone.
``search`` is the best plan the searches find (a heuristic); ``best-known`` is the reference
(the proven optimum where the slot is small enough to list, else the best known plan with a
proven lower bound).

Beside these names a planner may be a class of one's own (:mod:`planner.planners.loader`):
``package.module:Class``, ``path/to/file.py:Class``, or a name an installed package adds to the
``splitinfer.planners`` entry-point group.

:func:`validate` is what ``plan``, ``launch`` and ``bench`` call first: every name known (a
class given by module or file loaded and checked to be a Planner), every learned planner's
policy present and trained for this scenario, a one-line
:class:`~splitinfer.core.errors.UserError` otherwise.
"""
from __future__ import annotations

import importlib
from typing import Iterable, Mapping

from splitinfer.core.errors import UserError
from splitinfer.core.extras import require

#: planner name -> "module:Class"
PLANNERS = {
    "greedy": "planner.planners.greedy:GreedyPlanner",
    "greedy+search": "planner.planners.greedy:GreedySearchPlanner",
    "greedy-placed": "planner.planners.greedy:GreedyPlacedPlanner",
    "random": "planner.planners.random:RandomPlanner",
    "random+search": "planner.planners.random:RandomSearchPlanner",
    "static": "planner.planners.static:StaticPlanner",
    "static+search": "planner.planners.static:StaticSearchPlanner",
    "ppo": "planner.planners.learned:PPOPlanner",  # the policy's plan, then the shared search
    "ppo-raw": "planner.planners.learned:PPORawPlanner",  # the policy's own plan
    "imitation": "planner.planners.learned:ImitationPlanner",  # the imitation policy's plan, then the search
    "imitation-raw": "planner.planners.learned:ImitationRawPlanner",
    "a2c": "planner.planners.learned:A2CPlanner",
    "a2c-raw": "planner.planners.learned:A2CRawPlanner",
    "search": "planner.planners.search:SearchPlanner",
    "best-known": "planner.planners.best_known:BestKnownPlanner",
}

#: learned planner -> the policy algorithm it serves
LEARNED = {"ppo": "ppo", "ppo-raw": "ppo", "imitation": "imitation", "imitation-raw": "imitation",
           "a2c": "a2c", "a2c-raw": "a2c"}

RENAMED = {"optimal": "planner 'optimal' was a heuristic and is now called 'search'; the reference once "
                      "called 'exact' is 'best-known' (proven optimal where it meets its bound, else best known with a bound)",
           "exact": "planner 'exact' is now called 'best-known': it is proven optimal only on slots small "
                    "enough to list or where its plan meets its proven lower bound, elsewhere it is the best "
                    "known plan with that bound"}


def check_name(name: str) -> None:
    """A one-line UserError unless ``name`` is a planner: a built-in name, an installed one, or a
    Planner class given as ``module:Class`` or ``file.py:Class`` (loaded here, so checked)."""
    if name in RENAMED:
        raise UserError(RENAMED[name])
    if name not in PLANNERS:  # a built-in's module loads when it is made
        planner_class(name)


def planner_class(name: str) -> type:
    """The class ``--planner name`` stands for."""
    from planner.planners.loader import installed, is_spec, load_class

    if name in RENAMED:
        raise UserError(RENAMED[name])
    if name in PLANNERS:
        module_name, _, cls_name = PLANNERS[name].partition(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                raise UserError(f"planner {name!r} is not available in this build") from None
            raise
        return getattr(module, cls_name)
    if is_spec(name):
        return load_class(name)
    added = installed()
    if name in added:
        return load_class(added[name])
    extra = f"; installed: {', '.join(added)}" if added else ""
    raise UserError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}{extra}, "
                    "or give a class of your own: package.module:Class or path/to/file.py:Class")


def make_planner(name: str, scenario, **kwargs):
    """A planner by name, as ``--planner`` gives it."""
    planner = planner_class(name)(scenario, **kwargs)
    if planner.name == "base":  # a class of one's own that sets no name: its plans carry the class's
        planner.name = type(planner).__name__
    return planner


#: planners that solve the flow MILP with HiGHS (the ``[solver]`` extra)
SOLVER = ("search", "static", "static+search", "best-known")


def validate(names: Iterable[str], scenario, policies: Mapping[str, str | None] | None = None) -> None:
    """Raise a one-line UserError unless every planner in ``names`` can plan ``scenario``.

    ``policies`` maps a policy algorithm (``"ppo"``, ``"a2c"``) to a policy path given by the
    user; without one the bundled policy for the scenario must exist and fit. Cheap: reads
    policy headers, solves nothing.
    """
    from planner.policy.serving import resolve

    policies = policies or {}
    for name in names:
        check_name(name)
        if name in SOLVER:
            require(f"planner {name!r}", "highspy")
        if name in LEARNED:
            resolve(LEARNED[name], scenario, policies.get(LEARNED[name]))


def available(scenario, policies: Mapping[str, str | None] | None = None) -> list[str]:
    """Every planner that can plan ``scenario`` (learned ones only where a policy fits)."""
    out = []
    for name in PLANNERS:
        try:
            validate([name], scenario, policies)
        except UserError:
            continue
        out.append(name)
    return out


def default_planner(scenario) -> str:
    """``"ppo"`` when a bundled PPO policy fits ``scenario``, else ``"imitation"`` when a bundled
    imitation policy does, else ``"greedy"``."""
    from planner.policy.serving import find_bundled

    return next((algo for algo in ("ppo", "imitation") if find_bundled(algo, scenario) is not None), "greedy")
