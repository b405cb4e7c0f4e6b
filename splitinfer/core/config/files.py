"""Scenario files: a TOML file read into the flat dotted keys the overrides take."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from splitinfer.core.errors import UserError


def flatten_toml(table: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_toml(v, key + "."))
        else:
            out[key] = v
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    import tomllib

    path = Path(path)
    if path.is_dir():
        raise UserError(f"--config {path} is a folder; give a .toml file")
    if not path.is_file():
        raise UserError(f"config file not found: {path}")
    try:
        return flatten_toml(tomllib.loads(path.read_text()))
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"config file {path} is not valid TOML: {exc}") from None
