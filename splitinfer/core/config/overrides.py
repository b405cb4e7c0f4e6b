"""User overrides of a scenario: presets, TOML files, ``--set key=value``, dotted keys.

Later wins: preset, then TOML file, then explicit overrides. Values are coerced to the type of
the field they replace; the scenario is built once from all of them, so it is validated once,
whole (a setting that only makes sense together with a later one is not refused early).
"""
from __future__ import annotations

import dataclasses
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from splitinfer.core.config.files import read_toml
from splitinfer.core.config.kinds import PREFIX, kinds_from_table
from splitinfer.core.config.scenario import Scenario
from splitinfer.core.defaults import DEFAULT_NET, REQUESTS_PER_SLOT, net_defaults
from splitinfer.core.errors import UserError


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {"channel.bandwidth_hz": 1e3, "clock": "virtual"},
}


def _field_types(cls) -> dict[str, Any]:
    return {f.name: f for f in fields(cls)}


def _coerce(value: Any, current: Any, key: str) -> Any:
    """Turn a CLI/TOML value into the type of the field it replaces."""
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                return value.lower() in ("1", "true", "yes", "on")
            return bool(value)
        if isinstance(current, tuple):
            items = value.split(",") if isinstance(value, str) else list(value)
            items = [i.strip() if isinstance(i, str) else i for i in items if i != ""]
            return tuple(int(i) for i in items) if key == "hot_cells" else tuple(str(i) for i in items)
        if isinstance(current, int) and not isinstance(current, bool):
            f = float(value)
            if not f.is_integer():
                raise ValueError
            return int(f)
        if isinstance(current, float) or key.endswith("slot_s"):
            return float(value)
        if current is None or isinstance(current, str):
            return None if value in (None, "", "none") else str(value)
    except (TypeError, ValueError):
        pass
    raise UserError(f"bad value for {key}: {value!r}")


def apply_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """Apply dotted-key overrides (``channel.bandwidth_hz``) and return a new, validated scenario.

    The new values are collected first and the scenario is made once from all of them (making it
    validates it), so the order of the keys never matters.
    """
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        path = key.split(".")
        name = _field_name(scenario, path[0], key)
        changes[name] = _updated(changes.get(name, getattr(scenario, name)), name, path[1:], value, key)
    return replace(scenario, **changes)


def _field_name(obj: Any, part: str, full_key: str) -> str:
    known = _field_types(type(obj))
    name = part.replace("-", "_")
    if name not in known:
        raise UserError(f"unknown setting {full_key!r}; known here: {', '.join(sorted(known))}")
    return name


def _updated(current: Any, name: str, rest: list[str], value: Any, full_key: str) -> Any:
    """Field ``name``'s new value: ``current`` with ``value`` set at the sub-path ``rest``."""
    if rest:
        if not dataclasses.is_dataclass(current):
            raise UserError(f"setting {full_key!r}: {name} has no sub-settings")
        sub = _field_name(current, rest[0], full_key)
        return replace(current, **{sub: _updated(getattr(current, sub), sub, rest[1:], value, full_key)})
    if dataclasses.is_dataclass(current):
        if not isinstance(value, dict):
            raise UserError(f"setting {full_key!r} needs a table of sub-settings")
        for k, v in value.items():
            sub_key = f"{full_key}.{k}"
            sub = _field_name(current, k, sub_key)
            current = replace(current, **{sub: _updated(getattr(current, sub), sub, [], v, sub_key)})
        return current
    return _coerce(value, current, full_key)


def resolve_scenario(preset: str = "default", toml_path: str | Path | None = None,
                     overrides: dict[str, Any] | None = None) -> Scenario:
    """The one way to a validated Scenario, for every command and benchmark.

    The net's row of the per-net table (:mod:`splitinfer.core.defaults`: slot length, slots,
    requests), then the preset, the TOML file and the explicit overrides: later wins. The net is
    the one they name, else :data:`~splitinfer.core.defaults.DEFAULT_NET`. Unless ``requests``
    is set, it is :data:`~splitinfer.core.defaults.REQUESTS_PER_SLOT` times the slots (set or not).
    """
    if preset not in PRESETS:
        raise UserError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    merged: dict[str, Any] = dict(PRESETS[preset])
    if toml_path is not None:
        merged.update(read_toml(toml_path))
    merged.update(overrides or {})
    merged["preset"] = preset
    row = net_defaults(str(merged.get("net", DEFAULT_NET)))
    merged.setdefault("slot_s", row.slot_s)
    merged.setdefault("slots", row.slots)
    if "requests" not in merged:
        slots = _coerce(merged["slots"], 0, "slots")
        merged["requests"] = REQUESTS_PER_SLOT * slots
    base = Scenario()
    kinds = kinds_from_table(merged, str(toml_path or "--devices"))
    if kinds:  # device kinds from TOML (splitinfer calibrate); a file of kinds alone runs on them
        for key in [k for k in merged if k.startswith(PREFIX)]:
            del merged[key]
        merged.setdefault("devices", ",".join(kinds))
        base = dataclasses.replace(base, custom_kinds=tuple(kinds.values()))
    return apply_overrides(base, merged)


def parse_set_args(items: list[str]) -> dict[str, str]:
    """``--set key=value`` pairs from the CLI."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set takes key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out
