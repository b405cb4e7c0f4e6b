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

Why one module of over 300 lines: the three nets' cuts and their plain-data specs are one
contract (a spec must rebuild exactly the unit it was cut from); apart, they would drift.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import nn

from splitinfer.core.errors import UserError
from splitinfer.core.netnames import INPUT_SHAPES, NET_NAMES  # noqa: F401  (re-exported)
#: Weights the package ships (LeNet trained on scikit-learn's digits; see splitinfer.lenet_training).
BUNDLED_WEIGHTS = {"lenet": Path(__file__).parents[1] / "data" / "lenet_digits.pt"}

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


def _torch_model(name: str) -> nn.Module:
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
    for j, group in enumerate(_group_units(_ordered_modules(_torch_model(name))), start=1):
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


def default_weights(net: str) -> Path | None:
    return BUNDLED_WEIGHTS.get(net)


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
    reference = materialize(_torch_model(name))
    _share_modules(reference, specs, units)
    if state is not None:
        _check_no_extra_keys(reference, state, str(path))
    return SplitNet(name, INPUT_SHAPES[name], specs, units, reference.eval())


def _share_modules(reference: nn.Module, specs: list[UnitSpec], units: list[nn.Sequential]) -> None:
    """Point the reference model's weighted modules at the units' modules (one copy of weights)."""
    for spec, unit in zip(specs, units):
        for mspec, module in zip(spec.modules, unit):
            if mspec.key is not None:
                parent_name, _, child = mspec.key.rpartition(".")
                setattr(reference.get_submodule(parent_name), child, module)


def _check_no_extra_keys(reference: nn.Module, state: dict, source: str) -> None:
    extra = sorted(set(state) - set(reference.state_dict()))
    if extra:
        raise UserError(f"weights file {source} has tensors this net does not use, e.g. {extra[0]!r}")


def validate_weights(net: str, path: str | Path) -> None:
    """Check a state-dict file against every layer of ``net`` (names, shapes, no extras)."""
    state = read_state_dict(path)
    specs = unit_specs(net)
    for spec in specs:
        load_unit_weights(spec.build("meta"), spec, _MetaState(state), str(path))
    reference = _torch_model(net)
    _check_no_extra_keys(reference, state, str(path))


class _MetaState(dict):
    """A state dict view whose tensors only need names and shapes (copying into meta is a no-op)."""

    def __init__(self, state: dict[str, torch.Tensor]) -> None:
        super().__init__({k: torch.empty(v.shape, device="meta") for k, v in state.items()})


if __name__ == "__main__":
    print(f"wrote {write_spec_cache()}")
