"""The net's layers one UAV holds: built when a slot's plan gives them to it, dropped when not.

:class:`Layers` owns what it takes to build a layer (the net's unit specs, its seed, its weights:
bundled, from a file, or seeded) and the cost model's accounting of them (m_j and the memory
mode), and ``units``: the layers held now (paper layer -> ``nn.Sequential``), which the compute
part runs. Whether a slot's layers fit the UAV's memory budget is decided by the UAV
(:meth:`devices.uav.Uav.enter_slot`) from two figures this part gives: the cost model's
(:meth:`Layers.weight_bytes`) and what the tensors really take (:meth:`Layers.bytes_with`).
"""
from __future__ import annotations

from typing import Any

from devices.memory import tensor_bytes_held
from splitinfer.core.caps import held_weight_bytes


class Layers:
    """The layers held now, and how to build the others."""

    def __init__(self) -> None:
        self.units: dict[int, Any] = {}  # paper layer -> nn.Sequential
        self.net = ""
        self.seed = 0
        self.specs: dict[int, Any] = {}  # paper layer -> splitinfer.core.nets.UnitSpec
        self.state = None  # the weights' state dict; None: seeded weights
        self.source = ""  # where ``state`` was read from, for its error messages
        self.param_bytes: dict[int, int] = {}  # m_j, from the cost model
        self.memory_mode = "resident"

    def configure(self, msg: dict) -> None:
        """The net of a ``configure`` message: its specs, weights and accounting; nothing held."""
        from splitinfer.core.nets import UnitSpec
        from splitinfer.core.weights import default_weights, read_state_dict

        self.net = msg["net"]
        self.seed = int(msg["seed"])
        self.specs = {s["index"]: UnitSpec.from_json(s) for s in msg["specs"]}
        weights = msg["weights"]
        self.state = None
        if weights["mode"] == "bundled":
            path = default_weights(self.net)
            self.state = read_state_dict(path) if path is not None else None
            self.source = str(path)
        elif weights["mode"] == "file":
            self.state = read_state_dict(weights["path"])
            self.source = weights["path"]
        self.units = {}
        self.param_bytes = {int(j): int(b) for j, b in msg["weight_bytes"].items()}
        self.memory_mode = msg["memory_mode"]

    def weight_bytes(self, uses: list[int]) -> int:
        """The cost model's weight bytes for ``uses`` (one entry per request's layer)."""
        return held_weight_bytes(self.param_bytes, uses, self.memory_mode)

    def keep_only(self, hold: list[int]) -> None:
        for j in [j for j in self.units if j not in hold]:
            del self.units[j]

    def build(self, hold: list[int]) -> dict[int, Any]:
        """The layers of ``hold`` not held yet, built (not held until :meth:`add`)."""
        from splitinfer.core.split_net import build_unit

        fresh = {}
        for j in hold:
            if j not in self.units:
                fresh[j] = build_unit(self.specs[j], self.net, self.seed, self.state, self.source)
        return fresh

    def bytes_with(self, fresh: dict[int, Any]) -> int:
        """What the weight tensors of the layers held and of ``fresh`` really take."""
        return tensor_bytes_held([*self.units.values(), *fresh.values()])

    def add(self, fresh: dict[int, Any]) -> None:
        self.units.update(fresh)

    def drop_all(self) -> None:
        """A refusing UAV holds nothing: its requests must not run half-loaded."""
        self.units = {}
