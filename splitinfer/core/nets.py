"""The three CNNs, cut into the paper's layers.

A *paper layer* (a "unit") is one weighted module plus the parameter-free modules around it:
conv unit = conv + ReLU (+ pool); FC unit = (avgpool + flatten) + (dropout) + linear + ReLU.
AlexNet and VGG16 come from torchvision (``weights=None``) and are split along their own
``features`` / ``avgpool`` / ``classifier`` structure; ``forward`` there calls ``torch.flatten``
as a function, so an explicit ``nn.Flatten`` is put into the first FC unit.

Every unit is also described as plain data (:class:`ModuleSpec` tuples), so a worker process can
rebuild exactly its own units with ``torch.nn`` alone, without importing torchvision, and fill
them with the same weights: either from a per-unit seed (:func:`init_unit`) or from a state-dict
file in torchvision's key format (:func:`load_unit_weights`).

Building a whole net with its weights is :mod:`splitinfer.core.split_net`; weight files are
:mod:`splitinfer.core.weights`.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import nn

from splitinfer.core.errors import UserError
from splitinfer.core.netnames import NET_NAMES

_WEIGHTED = (nn.Conv2d, nn.Linear)
_LEADS_FC = (nn.AdaptiveAvgPool2d, nn.Flatten, nn.Dropout)
# Constructor arguments kept when a module is turned into data, by module type.
_SPEC_ARGS = {
    "Conv2d": ("in_channels", "out_channels", "kernel_size", "stride", "padding", "dilation", "groups"),
    "Linear": ("in_features", "out_features"),
    "ReLU": (),
    "MaxPool2d": ("kernel_size", "stride", "padding", "dilation", "ceil_mode"),
    "AdaptiveAvgPool2d": ("output_size",),
    "Flatten": ("start_dim", "end_dim"),
    "Dropout": ("p",),
}


@dataclass(frozen=True)
class ModuleSpec:
    """One torch.nn module as data: its type, constructor arguments and state-dict prefix."""

    type: str
    args: tuple[tuple[str, Any], ...]
    key: str | None  # torchvision state-dict prefix ("features.0"), None for parameter-free

    def build(self, device: str | torch.device = "cpu") -> nn.Module:
        kwargs = dict(self.args)
        if self.type in ("Conv2d", "Linear"):
            kwargs["device"] = device
        return getattr(nn, self.type)(**kwargs)

    def to_json(self) -> dict:
        return {"type": self.type, "args": [[k, _jsonable(v)] for k, v in self.args], "key": self.key}

    @classmethod
    def from_json(cls, d: dict) -> "ModuleSpec":
        return cls(d["type"], tuple((k, _tupled(v)) for k, v in d["args"]), d["key"])


@dataclass(frozen=True)
class UnitSpec:
    """One paper layer: its 1-based index, a readable name and its modules."""

    index: int
    name: str
    modules: tuple[ModuleSpec, ...]

    def build(self, device: str | torch.device = "cpu") -> nn.Sequential:
        return nn.Sequential(*(m.build(device) for m in self.modules)).eval()

    def to_json(self) -> dict:
        return {"index": self.index, "name": self.name, "modules": [m.to_json() for m in self.modules]}

    @classmethod
    def from_json(cls, d: dict) -> "UnitSpec":
        return cls(d["index"], d["name"], tuple(ModuleSpec.from_json(m) for m in d["modules"]))


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _tupled(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def _module_spec(module: nn.Module, key: str | None) -> ModuleSpec:
    kind = type(module).__name__
    if kind not in _SPEC_ARGS:
        raise ValueError(f"cannot describe module type {kind} as data")
    args = tuple((a, getattr(module, a)) for a in _SPEC_ARGS[kind])
    if kind in ("Conv2d", "Linear"):
        args += (("bias", module.bias is not None),)
    return ModuleSpec(kind, args, key if isinstance(module, _WEIGHTED) else None)


class LeNet5(nn.Module):
    """LeNet-5 for 3x32x32 inputs, laid out like torchvision's nets (features / classifier)."""

    def __init__(self, num_classes: int = 10) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(3, 6, kernel_size=5), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(6, 16, kernel_size=5), nn.ReLU(inplace=True), nn.MaxPool2d(2),
        )
        self.classifier = nn.Sequential(
            nn.Linear(16 * 5 * 5, 120), nn.ReLU(inplace=True),
            nn.Linear(120, 84), nn.ReLU(inplace=True),
            nn.Linear(84, num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.classifier(torch.flatten(self.features(x), 1))


def torch_model(name: str) -> nn.Module:
    with torch.device("meta"):
        if name == "lenet":
            return LeNet5()
        import torchvision  # only the coordinator's side needs it; workers build from specs

        return getattr(torchvision.models, name)(weights=None)


def _ordered_modules(model: nn.Module) -> list[tuple[str | None, nn.Module]]:
    """The model's forward order as (state-dict prefix, module), flatten made explicit."""
    seq: list[tuple[str | None, nn.Module]] = [(f"features.{i}", m) for i, m in enumerate(model.features)]
    if hasattr(model, "avgpool"):
        seq.append(("avgpool", model.avgpool))
    seq.append((None, nn.Flatten(1)))
    seq += [(f"classifier.{i}", m) for i, m in enumerate(model.classifier)]
    return seq


def _group_units(seq: list[tuple[str | None, nn.Module]]) -> list[list[tuple[str | None, nn.Module]]]:
    """Cut at every conv/linear; avgpool, flatten and dropout lead the next linear unit."""
    units: list[list] = []
    pending: list = []
    for key, module in seq:
        if isinstance(module, _WEIGHTED):
            units.append(pending + [(key, module)])
            pending = []
        elif isinstance(module, _LEADS_FC) or not units:
            pending.append((key, module))
        else:
            units[-1].append((key, module))
    if pending:
        units[-1].extend(pending)
    return units


def _unit_name(modules: Sequence[tuple[str | None, nn.Module]], counts: dict[str, int]) -> str:
    kind = "conv" if any(isinstance(m, nn.Conv2d) for _, m in modules) else "fc"
    counts[kind] = counts.get(kind, 0) + 1
    return f"{kind}{counts[kind]}"


def unit_specs(name: str) -> list[UnitSpec]:
    """The paper layers of ``name`` as data (no weights are allocated).

    For the torchvision nets they come from :data:`SPEC_CACHE` while the installed torchvision
    is the version that file was derived from: ``import torchvision`` imports ``torch._dynamo``
    (about 2 s, on the coordinator's start-up path). Otherwise, and always for
    :func:`derive_unit_specs`, from torchvision's model itself."""
    check_net_name(name)
    cached = _cached_specs(name)
    return cached if cached is not None else derive_unit_specs(name)


def derive_unit_specs(name: str) -> list[UnitSpec]:
    """The paper layers of ``name``, split from the library's model (see :func:`unit_specs`)."""
    check_net_name(name)
    counts: dict[str, int] = {}
    specs = []
    for j, group in enumerate(_group_units(_ordered_modules(torch_model(name))), start=1):
        specs.append(UnitSpec(j, _unit_name(group, counts), tuple(_module_spec(m, k) for k, m in group)))
    return specs


#: The torchvision nets' unit specs as :func:`derive_unit_specs` gives them, with the torchvision
#: version they were derived from (``python -m splitinfer.core.nets`` rewrites it; a test checks it).
SPEC_CACHE = Path(__file__).parents[1] / "data" / "unit_specs.json"


def _torchvision_version() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("torchvision")
    except PackageNotFoundError:
        return None


def _cached_specs(name: str) -> list[UnitSpec] | None:
    if name == "lenet":
        return None  # LeNet5 is defined here: deriving it imports nothing
    import json

    try:
        doc = json.loads(SPEC_CACHE.read_text())
    except (OSError, ValueError):
        return None
    if doc.get("torchvision") != _torchvision_version() or name not in doc.get("nets", {}):
        return None
    return [UnitSpec.from_json(u) for u in doc["nets"][name]]


def write_spec_cache(path: Path = SPEC_CACHE) -> Path:
    import json

    nets = {n: [u.to_json() for u in derive_unit_specs(n)] for n in NET_NAMES if n != "lenet"}
    path.write_text(json.dumps({"torchvision": _torchvision_version(), "nets": nets}, indent=1) + "\n")
    return path


def check_net_name(name: str) -> None:
    if name not in NET_NAMES:
        raise UserError(f"unknown net {name!r}; choose one of {', '.join(NET_NAMES)}")


def unit_seed(seed: int, net: str, index: int) -> int:
    """A seed per (run seed, net, layer), so any process can build any layer on its own."""
    digest = hashlib.sha256(f"{net}:{seed}:{index}".encode()).digest()
    return int.from_bytes(digest[:8], "little") & ((1 << 63) - 1)


def init_unit(unit: nn.Sequential, seed: int, net: str, index: int) -> None:
    """Deterministic weights for one layer: torch's default init under a per-layer seed."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(unit_seed(seed, net, index))
        for module in unit:
            if hasattr(module, "reset_parameters"):
                module.reset_parameters()


if __name__ == "__main__":
    print(f"wrote {write_spec_cache()}")
