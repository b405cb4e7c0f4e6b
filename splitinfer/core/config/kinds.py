"""Device kinds beyond the built-in ones: ``[device_kinds.NAME]`` tables in TOML.

``splitinfer calibrate`` writes one; ``--devices FILE.toml`` (alone or among kind names) and
``--config FILE.toml`` read them; ``splitinfer worker --device FILE.toml`` runs as one.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from splitinfer.core.config.scenario import DEVICE_KINDS, DeviceKind
from splitinfer.core.errors import UserError

PREFIX = "device_kinds."


def kinds_from_table(flat: dict[str, Any], source: str) -> dict[str, DeviceKind]:
    """Device kinds from flattened TOML keys ``device_kinds.NAME.FIELD`` (one-line errors)."""
    fields: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        if key.startswith(PREFIX):
            name, _, f = key[len(PREFIX):].rpartition(".")
            if not name or f not in ("mults_per_s", "memory_bytes"):
                raise UserError(f"{source}: device kinds take mults_per_s and memory_bytes, got {key!r}")
            fields.setdefault(name, {})[f] = value
    kinds = {}
    for name, f in fields.items():
        if name in DEVICE_KINDS:
            raise UserError(f"{source}: device kind {name!r} is built in; give yours another name")
        try:
            e, m = float(f["mults_per_s"]), int(f["memory_bytes"])
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{source}: device kind {name!r} needs numbers mults_per_s and memory_bytes") from None
        if not (e > 0 and math.isfinite(e)) or m < 0:
            raise UserError(f"{source}: device kind {name!r} needs mults_per_s > 0 and memory_bytes >= 0")
        kinds[name] = DeviceKind(name, e, m)
    return kinds


def read_kinds(path: str | Path) -> dict[str, DeviceKind]:
    from splitinfer.core.config.files import read_toml

    kinds = kinds_from_table(read_toml(path), str(path))
    if not kinds:
        raise UserError(f"{path} holds no [device_kinds.NAME] table")
    return kinds


def resolve_kind(name_or_path: str) -> DeviceKind:
    """A built-in kind by name, or the (single) kind of a TOML file."""
    if name_or_path in DEVICE_KINDS:
        return DEVICE_KINDS[name_or_path]
    if not name_or_path.endswith(".toml"):
        raise UserError(f"unknown device kind {name_or_path!r}; choose from {', '.join(DEVICE_KINDS)} "
                        "or give a kind file (splitinfer calibrate --device-file FILE.toml)")
    kinds = read_kinds(name_or_path)
    if len(kinds) != 1:
        raise UserError(f"{name_or_path} holds {len(kinds)} device kinds; a worker runs as one")
    return next(iter(kinds.values()))


def kind_table(kind: DeviceKind) -> str:
    return f"[device_kinds.{kind.name}]\nmults_per_s = {kind.mults_per_s:.6g}\nmemory_bytes = {int(kind.memory_bytes)}\n"
