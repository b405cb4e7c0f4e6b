"""Weight files: the ones the package ships, reading a state dict, checking it against a net.

A weights file is a state dict in torchvision's key format (``features.0.weight``); every layer
takes its tensors by those keys (:func:`load_unit_weights`), checked by name and shape.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from splitinfer.core.errors import UserError
from splitinfer.core.nets import UnitSpec, torch_model, unit_specs

#: Weights the package ships (LeNet trained on scikit-learn's digits; see splitinfer.lenet_training).
BUNDLED_WEIGHTS = {"lenet": Path(__file__).parents[1] / "data" / "lenet_digits.pt"}


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """A state-dict file, memory-mapped so loading does not double peak memory."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"weights file not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", mmap=True, weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        first = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "mmap" in first or "zip" in first.lower() or "magic" in first.lower():
            first = "not a PyTorch checkpoint (a state dict saved with torch.save)"
        raise UserError(f"cannot read weights file {path}: {first}") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise UserError(f"weights file {path} is not a state dict of tensors")
    return state


def load_unit_weights(unit: nn.Sequential, spec: UnitSpec, state: dict[str, torch.Tensor], source: str) -> None:
    """Copy this layer's tensors from a torchvision-format state dict, checking names and shapes."""
    for module, mspec in zip(unit, spec.modules):
        if mspec.key is None:
            continue
        for pname, param in module.named_parameters(recurse=False):
            key = f"{mspec.key}.{pname}"
            if key not in state:
                raise UserError(f"weights file {source} has no tensor {key!r} (layer {spec.name})")
            tensor = state[key]
            if tuple(tensor.shape) != tuple(param.shape):
                raise UserError(
                    f"weights file {source}: {key} has shape {tuple(tensor.shape)}, "
                    f"layer {spec.name} needs {tuple(param.shape)}"
                )
            with torch.no_grad():
                param.copy_(tensor)


def default_weights(net: str) -> Path | None:
    return BUNDLED_WEIGHTS.get(net)


def check_no_extra_keys(reference: nn.Module, state: dict, source: str) -> None:
    extra = sorted(set(state) - set(reference.state_dict()))
    if extra:
        raise UserError(f"weights file {source} has tensors this net does not use, e.g. {extra[0]!r}")


def validate_weights(net: str, path: str | Path) -> None:
    """Check a state-dict file against every layer of ``net`` (names, shapes, no extras)."""
    state = read_state_dict(path)
    specs = unit_specs(net)
    for spec in specs:
        load_unit_weights(spec.build("meta"), spec, MetaState(state), str(path))
    reference = torch_model(net)
    check_no_extra_keys(reference, state, str(path))


class MetaState(dict):
    """A state dict view whose tensors only need names and shapes (copying into meta is a no-op)."""

    def __init__(self, state: dict[str, torch.Tensor]) -> None:
        super().__init__({k: torch.empty(v.shape, device="meta") for k, v in state.items()})
