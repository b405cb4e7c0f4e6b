"""Per-layer costs of a split network (paper eqs. 1-3), computed from the real modules.

c_j (``mults``): conv n_{j-1}/groups * s_j^2 * n_j * z_j^2 with z_j the conv output side before
pooling (eq. 1); FC n_{j-1} * n_j (eq. 2). m_j (``weight_bytes``): parameters * bytes per weight
(eq. 3). K_j (``out_bytes``): output activation elements * 4 (float32). K_0 is the input image
the capturing UAV sends. Shapes come from a forward pass on the meta device, so profiling VGG16
allocates nothing.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import torch
from torch import nn

from splitinfer.nets import INPUT_SHAPES, UnitSpec, unit_specs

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


def module_mults(module: nn.Module, out: torch.Tensor) -> int:
    """Multiplications of one weighted module for a batch-1 output ``out`` (eqs. 1-2)."""
    if isinstance(module, nn.Conv2d):
        kh, kw = module.kernel_size
        spatial = math.prod(out.shape[2:])
        return module.in_channels // module.groups * kh * kw * module.out_channels * spatial
    if isinstance(module, nn.Linear):
        return module.in_features * module.out_features
    return 0


def unit_cost(spec: UnitSpec, in_shape: tuple[int, ...], bytes_per_weight: int = 4) -> LayerCost:
    unit = spec.build("meta")
    x = torch.empty((1, *in_shape), device="meta")
    mults = 0
    for module in unit:
        x = module(x)
        mults += module_mults(module, x)
    params = sum(p.numel() for p in unit.parameters())
    return LayerCost(spec.index, spec.name, mults, params * bytes_per_weight,
                     x[0].numel() * ACTIVATION_BYTES, tuple(x.shape[1:]))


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
