"""Per-layer costs of a split network (paper eqs. 1-3), computed from the real modules.

c_j (``mults``): conv n_{j-1}/groups * s_j^2 * n_j * z_j^2 with z_j the conv output side before
pooling (eq. 1); FC n_{j-1} * n_j (eq. 2). m_j (``weight_bytes``): parameters * bytes per weight
(eq. 3). K_j (``out_bytes``): output activation elements * 4 (float32). K_0 is the input image
the capturing UAV sends. Shapes follow from each module's own arguments by the output-size
formulas torch documents (:func:`out_shape`); parameters are counted on modules built on the meta
device. So profiling VGG16 allocates nothing and runs no operator: a meta-device forward would
import ``torch._dynamo`` (about 2 s at every coordinator's start-up).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import torch
from torch import nn

from splitinfer.core.netnames import INPUT_SHAPES
from splitinfer.core.nets import UnitSpec, unit_specs

ACTIVATION_BYTES = 4  # float32 on the wire


@dataclass(frozen=True)
class LayerCost:
    index: int  # 1-based paper layer j
    name: str
    mults: int  # c_j
    weight_bytes: int  # m_j
    out_bytes: int  # K_j
    out_shape: tuple[int, ...]  # without the batch dimension


@dataclass(frozen=True)
class NetProfile:
    net: str
    input_shape: tuple[int, ...]
    input_bytes: int  # K_0
    layers: tuple[LayerCost, ...]

    @property
    def total_mults(self) -> int:
        return sum(layer.mults for layer in self.layers)

    @property
    def total_weight_bytes(self) -> int:
        return sum(layer.weight_bytes for layer in self.layers)

    @property
    def n_layers(self) -> int:
        return len(self.layers)

    def weight_bytes_by_layer(self) -> dict[int, int]:
        """m_j by paper layer j (1-based)."""
        return {layer.index: layer.weight_bytes for layer in self.layers}

    def in_bytes(self, j: int) -> int:
        """Bytes that flow into paper layer j (1-based): K_{j-1}."""
        return self.input_bytes if j == 1 else self.layers[j - 2].out_bytes

    def to_json(self) -> dict:
        return {
            "net": self.net,
            "input_shape": list(self.input_shape),
            "layers": [{**asdict(layer), "out_shape": list(layer.out_shape)} for layer in self.layers],
            "total_mults": self.total_mults,
            "total_weight_bytes": self.total_weight_bytes,
        }


def module_mults(module: nn.Module, out_shape: tuple[int, ...]) -> int:
    """Multiplications of one weighted module for a batch-1 output of ``out_shape`` (eqs. 1-2)."""
    if isinstance(module, nn.Conv2d):
        kh, kw = module.kernel_size
        spatial = math.prod(out_shape[2:])
        return module.in_channels // module.groups * kh * kw * module.out_channels * spatial
    if isinstance(module, nn.Linear):
        return module.in_features * module.out_features
    return 0


def _pair(v) -> tuple[int, int]:
    return (v, v) if isinstance(v, int) else tuple(v)


def _window_side(size: int, k: int, s: int, p: int, d: int, ceil: bool = False) -> int:
    """Output side of a sliding window (torch's Conv2d / MaxPool2d formulas)."""
    span = size + 2 * p - d * (k - 1) - 1
    out = (-(-span // s) if ceil else span // s) + 1
    if ceil and (out - 1) * s >= size + p:  # the last window must start inside the input or left padding
        out -= 1
    if out < 1:
        raise ValueError(f"input side {size} is too small for a window of {k} (stride {s}, padding {p})")
    return out


def out_shape(module: nn.Module, shape: tuple[int, ...]) -> tuple[int, ...]:
    """The output shape of ``module`` for an input of ``shape`` (batch dimension included),
    from the module's arguments alone: no operator runs."""
    if isinstance(module, (nn.Conv2d, nn.MaxPool2d)):
        n, c, h, w = shape
        conv = isinstance(module, nn.Conv2d)
        if conv and isinstance(module.padding, str):
            raise ValueError("string padding is not supported by the cost model")
        k, s, p, d = (_pair(getattr(module, a)) for a in ("kernel_size", "stride", "padding", "dilation"))
        ceil = False if conv else module.ceil_mode
        sides = tuple(_window_side(x, k[i], s[i], p[i], d[i], ceil) for i, x in enumerate((h, w)))
        return (n, module.out_channels if conv else c, *sides)
    if isinstance(module, nn.Linear):
        return (*shape[:-1], module.out_features)
    if isinstance(module, nn.AdaptiveAvgPool2d):
        size = _pair(module.output_size)
        return (*shape[:-2], *(shape[-2 + i] if v is None else v for i, v in enumerate(size)))
    if isinstance(module, nn.Flatten):
        start, end = (d % len(shape) for d in (module.start_dim, module.end_dim))
        return (*shape[:start], math.prod(shape[start:end + 1]), *shape[end + 1:])
    if isinstance(module, (nn.ReLU, nn.Dropout)):
        return shape
    raise ValueError(f"the cost model has no shape rule for {type(module).__name__}")


def unit_cost(spec: UnitSpec, in_shape: tuple[int, ...], bytes_per_weight: int = 4) -> LayerCost:
    unit = spec.build("meta")  # parameters without storage
    shape = (1, *in_shape)
    mults = 0
    for module in unit:
        shape = out_shape(module, shape)
        mults += module_mults(module, shape)
    params = sum(p.numel() for p in unit.parameters())
    return LayerCost(spec.index, spec.name, mults, params * bytes_per_weight,
                     math.prod(shape[1:]) * ACTIVATION_BYTES, tuple(shape[1:]))


@lru_cache(maxsize=None)
def net_profile(net: str, bytes_per_weight: int = 4) -> NetProfile:
    """The cost profile every planner, the env, the runtime and the reports share."""
    shape = INPUT_SHAPES[net]
    layers = []
    for spec in unit_specs(net):
        layer = unit_cost(spec, shape, bytes_per_weight)
        layers.append(layer)
        shape = layer.out_shape
    return NetProfile(net, INPUT_SHAPES[net], math.prod(INPUT_SHAPES[net]) * ACTIVATION_BYTES, tuple(layers))
