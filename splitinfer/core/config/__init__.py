"""Scenarios: the data (:mod:`.scenario`), user overrides (:mod:`.overrides`), validation (:mod:`.validation`).

Everything is re-exported here, so ``from splitinfer.core.config import Scenario`` keeps working.
"""
from splitinfer.core.config.overrides import (PRESETS, apply_overrides, flatten_toml, parse_set_args,
                                         read_toml, resolve_scenario)
from splitinfer.core.config.scenario import (DEFAULT_DEVICE_MIX, DEVICE_KINDS, MIB, NET_SLOT_S, ChannelConfig,
                                        DeviceKind, GridConfig, Scenario)
from splitinfer.core.config.validation import validate

__all__ = ["DEFAULT_DEVICE_MIX", "DEVICE_KINDS", "MIB", "NET_SLOT_S", "PRESETS", "ChannelConfig", "DeviceKind",
           "GridConfig", "Scenario", "apply_overrides", "flatten_toml", "parse_set_args", "read_toml",
           "resolve_scenario", "validate"]
