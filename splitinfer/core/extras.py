"""Which optional install (``pip install 'splitinfer[EXTRA]'``) brings which library.

``pip install splitinfer`` alone installs what ``launch`` and ``worker`` need (torch, Zenoh,
numpy, cryptography, orjson, rich); training, the MILP solver and figures are extras. A command
or planner that needs one calls :func:`require` before its work starts, which says in one line
what to install instead of a traceback from deep inside.
"""
from __future__ import annotations

import importlib.util

from splitinfer.core.errors import UserError

#: importable module -> (the distribution that provides it, the extra that installs it)
PROVIDERS = {
    "stable_baselines3": ("stable-baselines3", "train"),
    "sb3_contrib": ("sb3-contrib", "train"),
    "gymnasium": ("gymnasium", "train"),
    "sklearn": ("scikit-learn", "train"),
    "highspy": ("highspy", "solver"),
    "matplotlib": ("matplotlib", "figures"),
}


class MissingExtra(UserError):
    """A library of an extra that is not installed; the message names the install command."""


def present(module: str) -> bool:
    """Whether ``module`` can be imported here (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(what: str, *modules: str, extra: str | None = None) -> None:
    """Raise :class:`MissingExtra` for the first of ``modules`` that is not installed, e.g.
    ``training needs stable-baselines3: pip install 'splitinfer[train]'`` (``extra``: name that
    extra instead of the module's own, for a command that needs several)."""
    for module in modules:
        if not present(module):
            dist, own = PROVIDERS[module]
            raise MissingExtra(f"{what} needs {dist}: pip install 'splitinfer[{extra or own}]'")
