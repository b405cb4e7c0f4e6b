"""Planners from outside the package: ``--planner package.module:Class``, ``--planner
path/to/file.py:Class``, and the names installed packages add through the ``splitinfer.planners``
entry-point group.

A package adds a name in its own ``pyproject.toml``::

    [project.entry-points."splitinfer.planners"]
    nearest = "my_planners.nearest:NearestPlanner"

and ``--planner nearest`` then loads that class. Every way in ends in :func:`load_class`'s check:
the module imports, it has the class, and the class is a :class:`~planner.planners.base.Planner`;
otherwise a one-line :class:`~splitinfer.core.errors.UserError` says which of the three failed.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from splitinfer.core.errors import UserError

#: the entry-point group installed packages add planner names to
ENTRY_POINT_GROUP = "splitinfer.planners"

#: a planner file's resolved path -> its module, so a file is run once however often it is named
_FILES: dict[Path, object] = {}


def is_spec(name: str) -> bool:
    """Whether ``name`` names a class (``module:Class`` or ``file.py:Class``) rather than a planner name."""
    return ":" in name


def installed() -> dict[str, str]:
    """Planner names the installed packages add (entry-point group :data:`ENTRY_POINT_GROUP`): name -> ``module:Class``."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _load_file(path: Path, spec: str):
    path = path.resolve()
    if path in _FILES:
        return _FILES[path]
    if not path.is_file():
        raise UserError(f"planner {spec!r}: no file {path}")
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:8]
    name = f"splitinfer_user_planner_{path.stem}_{digest}"
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # dataclasses and pickling look their module up by name
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise UserError(f"planner {spec!r}: {path.name} does not load: {type(exc).__name__}: {exc}") from None
    _FILES[path] = module
    return module


def _load_module(module_name: str, spec: str):
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            raise UserError(f"planner {spec!r}: no module named {module_name!r} "
                            "(is its folder on PYTHONPATH, or give its file: path/to/file.py:Class)") from None
        raise UserError(f"planner {spec!r}: module {module_name!r} does not load: {exc}") from None
    except Exception as exc:
        raise UserError(f"planner {spec!r}: module {module_name!r} does not load: "
                        f"{type(exc).__name__}: {exc}") from None


def load_class(spec: str) -> type:
    """The Planner subclass ``spec`` names: ``package.module:Class`` or ``path/to/file.py:Class``."""
    from planner.planners.base import Planner

    target, _, cls_name = spec.rpartition(":")
    if not target or not cls_name.isidentifier():
        raise UserError(f"planner {spec!r}: give module:Class or path/to/file.py:Class")
    if target.endswith(".py") or "/" in target:
        module = _load_file(Path(target), spec)
    else:
        module = _load_module(target, spec)
    cls = getattr(module, cls_name, None)
    if cls is None:
        where = target if target.endswith(".py") else f"module {target!r}"
        raise UserError(f"planner {spec!r}: {where} has no {cls_name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Planner)):
        raise UserError(f"planner {spec!r}: {cls_name} is not a Planner "
                        "(subclass planner.planners.base.Planner and implement decide)")
    if getattr(cls, "__abstractmethods__", None):
        raise UserError(f"planner {spec!r}: {cls_name} does not implement {', '.join(sorted(cls.__abstractmethods__))}")
    return cls
