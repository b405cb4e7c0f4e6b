"""Scenarios: the data (:mod:`.scenario`), user overrides (:mod:`.overrides`), validation (:mod:`.validation`).

The package is the public face of all three: ``from splitinfer.core.config import Scenario,
resolve_scenario``. :func:`resolve_scenario` is the one way from a preset, a TOML file and
overrides to a Scenario.
"""
from splitinfer.core.config.files import flatten_toml, read_toml
from splitinfer.core.config.overrides import PRESETS, apply_overrides, parse_set_args, resolve_scenario
from splitinfer.core.config.scenario import (DEFAULT_DEVICE_MIX, DEVICE_KINDS, MIB, NET_SLOT_S, ChannelConfig,
                                        DeviceKind, GridConfig, Scenario)
from splitinfer.core.config.validation import validate

__all__ = ["DEFAULT_DEVICE_MIX", "DEVICE_KINDS", "MIB", "NET_SLOT_S", "PRESETS", "ChannelConfig", "DeviceKind",
           "GridConfig", "Scenario", "apply_overrides", "flatten_toml", "parse_set_args", "read_toml",
           "resolve_scenario", "validate"]
