"""A whole net, ready to run: its layers with their weights and the unsplit reference model.

The reference shares the layers' modules (one copy of the weights), so a split run and the
unsplit model compute with the very same tensors; :func:`build_unit` builds one layer alone, as
a worker does for the layers it holds.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from splitinfer.core.netnames import INPUT_SHAPES
from splitinfer.core.nets import UnitSpec, check_net_name, init_unit, torch_model, unit_specs
from splitinfer.core.weights import check_no_extra_keys, default_weights, load_unit_weights, read_state_dict


@dataclass
class SplitNet:
    """A network as its ordered paper layers, plus the unsplit reference model sharing their modules."""

    name: str
    input_shape: tuple[int, int, int]
    specs: list[UnitSpec]
    units: list[nn.Sequential]
    reference: nn.Module

    def forward_split(self, x: torch.Tensor) -> torch.Tensor:
        for unit in self.units:
            x = unit(x)
        return x


def materialize(module: nn.Module) -> nn.Module:
    """Give a module built on the meta device uninitialised CPU storage, in place; returns it.

    What ``module.to_empty(device="cpu")`` does, but through ``torch.empty``: ``to_empty`` goes
    through torch's Python reference ops, whose first call imports sympy and
    ``torch.fx.experimental.symbolic_shapes`` (about 1 s in every fresh process)."""
    for sub in module.modules():
        for name, p in list(sub.named_parameters(recurse=False)):
            setattr(sub, name, nn.Parameter(torch.empty(p.shape, dtype=p.dtype), requires_grad=p.requires_grad))
        for name, b in list(sub.named_buffers(recurse=False)):
            setattr(sub, name, torch.empty(b.shape, dtype=b.dtype))
    return module


def build_unit(spec: UnitSpec, net: str, seed: int, state: dict[str, torch.Tensor] | None = None,
               source: str = "") -> nn.Sequential:
    """One layer, ready to run: built on the meta device, then materialised once with its weights."""
    unit = materialize(spec.build("meta"))
    if state is None:
        init_unit(unit, seed, net, spec.index)
    else:
        load_unit_weights(unit, spec, state, source)
    return unit.eval()


def build_split_net(name: str, seed: int = 0, weights: str | Path | None = None) -> SplitNet:
    """The whole network: its layers (with weights) and the unsplit reference using the same modules.

    ``weights=None`` takes the bundled file where one exists (LeNet), else seeded weights;
    ``weights="seed"`` forces seeded weights.
    """
    check_net_name(name)
    specs = unit_specs(name)
    path = default_weights(name) if weights is None else (None if weights == "seed" else Path(weights))
    state = read_state_dict(path) if path is not None else None
    units = [build_unit(s, name, seed, state, str(path)) for s in specs]
    reference = materialize(torch_model(name))
    _share_modules(reference, specs, units)
    if state is not None:
        check_no_extra_keys(reference, state, str(path))
    return SplitNet(name, INPUT_SHAPES[name], specs, units, reference.eval())


def _share_modules(reference: nn.Module, specs: list[UnitSpec], units: list[nn.Sequential]) -> None:
    """Point the reference model's weighted modules at the units' modules (one copy of weights)."""
    for spec, unit in zip(specs, units):
        for mspec, module in zip(spec.modules, unit):
            if mspec.key is not None:
                parent_name, _, child = mspec.key.rpartition(".")
                setattr(reference.get_submodule(parent_name), child, module)
