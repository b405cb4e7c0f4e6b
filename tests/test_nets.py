"""The split networks: independent operation counts, totals, exact reproduction, weight files."""
import numpy as np
import pytest
import torch
from torch import nn

from splitinfer.core.costs import net_profile
from splitinfer.core.errors import UserError
from splitinfer.core.netnames import NET_NAMES
from splitinfer.core.nets import LeNet5, UnitSpec, unit_specs
from splitinfer.core.split_net import build_split_net, build_unit
from splitinfer.core.weights import validate_weights

TOTALS = {  # the figures: sum c_j, parameters
    "lenet": (651_720, 62_006),
    "alexnet": (716_767_232, 61_100_840),
    "vgg16": (15_470_264_320, 138_357_544),
}
LAYERS = {"lenet": 5, "alexnet": 8, "vgg16": 16}


@pytest.mark.parametrize("net", NET_NAMES)
def test_totals_match_the_published_counts(net):
    profile = net_profile(net)
    mults, params = TOTALS[net]
    assert profile.n_layers == LAYERS[net]
    assert profile.total_mults == mults
    assert profile.total_weight_bytes == 4 * params


@pytest.mark.parametrize("net", NET_NAMES)
def test_every_layer_count_equals_fvcore(net):
    """fvcore counts one multiply-add per conv/linear MAC; compare layer by layer on real modules."""
    from fvcore.nn import FlopCountAnalysis

    profile = net_profile(net)
    shape = profile.input_shape
    for spec, layer in zip(unit_specs(net), profile.layers):
        unit = spec.build("meta").to_empty(device="cpu")
        counts = FlopCountAnalysis(unit, torch.zeros((1, *shape)))
        counts.unsupported_ops_warnings(False).uncalled_modules_warnings(False)
        by_module = counts.by_module()
        weighted = [str(i) for i, m in enumerate(unit) if isinstance(m, (nn.Conv2d, nn.Linear))]
        assert len(weighted) == 1, spec
        assert by_module[weighted[0]] == layer.mults, (net, spec.name)
        shape = layer.out_shape


def test_lenet_layer_costs_by_hand():
    layers = net_profile("lenet").layers
    # conv1: 3 in, 5x5, 6 out, 28x28 out; conv2: 6 in, 5x5, 16 out, 10x10 out; then 400-120-84-10.
    assert [l.mults for l in layers] == [3 * 25 * 6 * 28 * 28, 6 * 25 * 16 * 10 * 10, 400 * 120, 120 * 84, 84 * 10]
    assert [l.out_shape for l in layers] == [(6, 14, 14), (16, 5, 5), (120,), (84,), (10,)]
    assert [l.out_bytes for l in layers] == [6 * 14 * 14 * 4, 16 * 25 * 4, 480, 336, 40]
    assert net_profile("lenet").input_bytes == 3 * 32 * 32 * 4


def test_alexnet_units_follow_torchvision_structure():
    names = [[m.type for m in s.modules] for s in unit_specs("alexnet")]
    assert names[0] == ["Conv2d", "ReLU", "MaxPool2d"]
    assert names[4] == ["Conv2d", "ReLU", "MaxPool2d"]
    # forward() flattens with a function call; the split makes it an explicit module in fc1
    assert names[5] == ["AdaptiveAvgPool2d", "Flatten", "Dropout", "Linear", "ReLU"]
    assert names[7] == ["Linear"]
    assert net_profile("alexnet").layers[0].out_shape == (64, 27, 27)  # conv1 56x56 -> pool 27x27


def _round_trip(t: torch.Tensor) -> torch.Tensor:
    """float32 -> bytes -> numpy -> tensor, as activations cross processes."""
    raw = t.detach().numpy().astype(np.float32).tobytes()
    return torch.from_numpy(np.frombuffer(raw, dtype=np.float32).copy()).reshape(t.shape)


@pytest.mark.parametrize("net", NET_NAMES)
def test_split_chain_with_byte_round_trips_equals_unsplit_model_bitwise(net):
    split = build_split_net(net, seed=3)
    if net != "lenet":
        import torchvision

        assert type(split.reference) is getattr(torchvision.models, {"alexnet": "AlexNet", "vgg16": "VGG"}[net])
    x = torch.randn((1, *split.input_shape), generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = split.reference(x)
        y = _round_trip(x)
        for unit in split.units:
            y = _round_trip(unit(y))
    assert torch.equal(y, expected)
    assert expected.abs().sum() > 0  # not a degenerate all-zero output


@pytest.mark.parametrize("net", NET_NAMES)
def test_no_layer_writes_into_its_input(net):
    """A worker runs a layer on a tensor over the received frame's own bytes
    (splitinfer.core.wire.bytes_tensor): memory no layer may write."""
    from splitinfer.core.wire import bytes_tensor, tensor_bytes

    split = build_split_net(net, seed=3)
    y = torch.randn((1, *split.input_shape), generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        for unit in split.units:
            dtype, shape, raw = tensor_bytes(y)
            kept = bytes(bytearray(raw))
            y = unit(bytes_tensor(dtype, shape, raw))
            assert raw == kept, f"{net} layer {unit} wrote into its input"


def test_workers_rebuild_identical_layers_from_data_alone():
    """A worker gets UnitSpec JSON and a seed; it must build the very same weights."""
    split = build_split_net("alexnet", seed=5)
    for spec, unit in zip(split.specs, split.units):
        rebuilt = build_unit(UnitSpec.from_json(spec.to_json()), "alexnet", seed=5)
        for a, b in zip(unit.state_dict().values(), rebuilt.state_dict().values()):
            assert torch.equal(a, b)
    other = build_unit(split.specs[0], "alexnet", seed=6)
    assert not torch.equal(other[0].weight, split.units[0][0].weight)


def test_torchvision_state_dict_loads_and_matches_torchvision_forward(tmp_path):
    import torchvision

    torch.manual_seed(0)
    tv = torchvision.models.alexnet(weights=None).eval()
    path = tmp_path / "alexnet.pt"
    torch.save(tv.state_dict(), path)
    split = build_split_net("alexnet", weights=path)
    x = torch.randn(1, 3, 227, 227)
    with torch.no_grad():
        assert torch.equal(split.forward_split(x), tv(x))


def test_bundled_lenet_weights_are_the_default_and_classify_digits():
    from splitinfer.core.images import image_set

    split = build_split_net("lenet")
    images = image_set("lenet")
    assert len(images) == 360 and images.labels is not None
    with torch.no_grad():
        right = sum(int(split.forward_split(x).argmax()) == y for x, y in zip(images.images, images.labels))
    assert right / len(images) > 0.95


def test_bad_weight_files_give_one_line_errors(tmp_path):
    with pytest.raises(UserError, match="not found"):
        build_split_net("lenet", weights=tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(UserError, match="cannot read"):
        validate_weights("lenet", garbage)
    state = LeNet5().state_dict()
    wrong = dict(state, **{"classifier.0.weight": torch.zeros(120, 401)})
    torch.save(wrong, tmp_path / "wrong.pt")
    with pytest.raises(UserError, match="classifier.0.weight has shape"):
        validate_weights("lenet", tmp_path / "wrong.pt")
    missing = {k: v for k, v in state.items() if k != "features.3.bias"}
    torch.save(missing, tmp_path / "missing_key.pt")
    with pytest.raises(UserError, match="no tensor 'features.3.bias'"):
        build_split_net("lenet", weights=tmp_path / "missing_key.pt")
    torch.save(state, tmp_path / "lenet.pt")
    with pytest.raises(UserError, match="features.0.weight has shape"):  # a LeNet file is no AlexNet
        validate_weights("alexnet", tmp_path / "lenet.pt")


def test_unknown_net_is_a_user_error():
    with pytest.raises(UserError, match="unknown net"):
        unit_specs("resnet50")


def _meta_forward_shape(module: nn.Module, shape: tuple[int, ...]) -> tuple[int, ...]:
    """The oracle: what torch itself computes for the shape (a forward on the meta device)."""
    return tuple(module.to("meta")(torch.empty(shape, device="meta")).shape)


@pytest.mark.parametrize("net", NET_NAMES)
def test_profile_shapes_equal_torch_forward_shapes(net):
    """The cost model's shapes come from formulas; torch's own forward must give the same ones."""
    profile = net_profile(net)
    shape = (1, *profile.input_shape)
    for spec, layer in zip(unit_specs(net), profile.layers):
        shape = _meta_forward_shape(spec.build("meta"), shape)
        assert shape[1:] == layer.out_shape, (net, spec.name)


@pytest.mark.parametrize("module, shape", [
    (nn.Conv2d(3, 8, 3, stride=2, padding=1), (1, 3, 17, 16)),
    (nn.Conv2d(4, 8, (3, 5), stride=(1, 2), padding=(2, 0), dilation=(2, 1), groups=2), (1, 4, 11, 13)),
    (nn.MaxPool2d(3, stride=2), (1, 2, 13, 13)),
    (nn.MaxPool2d(3, stride=2, ceil_mode=True), (1, 2, 14, 14)),
    (nn.MaxPool2d(2, stride=2, padding=1, ceil_mode=True), (1, 2, 5, 5)),
    (nn.MaxPool2d(2, dilation=2), (1, 1, 9, 8)),
    (nn.AdaptiveAvgPool2d((6, None)), (1, 3, 9, 7)),
    (nn.AdaptiveAvgPool2d(2), (1, 3, 9, 7)),
    (nn.Flatten(), (1, 3, 4, 5)),
    (nn.Flatten(2, 3), (1, 3, 4, 5)),
    (nn.Linear(5, 7), (1, 5)),
])
def test_shape_formulas_equal_torch_on_awkward_arguments(module, shape):
    from splitinfer.core.costs import out_shape

    assert out_shape(module, shape) == _meta_forward_shape(module, shape)


def test_profiling_and_building_layers_import_neither_dynamo_nor_sympy():
    """Each costs a coordinator or a worker 1-2 s at start-up (a meta forward, Module.to_empty,
    torchvision for the AlexNet / VGG16 specs)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    code = ("import sys\n"
            "from splitinfer.core.config import resolve_scenario\n"
            "resolve_scenario('default', overrides={'net': 'lenet'})\n"
            "assert 'torch' not in sys.modules, 'checking a scenario imported torch'\n"
            "from splitinfer.core.costs import net_profile\n"
            "from splitinfer.core.split_net import build_split_net\n"
            "net_profile('lenet'); build_split_net('lenet', seed=1)\n"
            "from devices.compute import prime_torch\n"
            "prime_torch()\n"
            "net_profile('alexnet'); net_profile('vgg16')\n"
            "bad = [m for m in ('torch._dynamo', 'sympy', 'torchvision') if m in sys.modules]\n"
            "assert not bad, bad\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=root,
                         env={**os.environ, "PYTHONPATH": str(root)})
    assert out.returncode == 0, out.stderr[-2000:]


def test_the_spec_cache_is_what_torchvision_gives_now(monkeypatch):
    """unit_specs reads the torchvision nets from a file (no torchvision import at start-up):
    it must be torchvision's own split, for the torchvision installed (else it is not used)."""
    import json

    import splitinfer.core.nets as nets

    doc = json.loads(nets.SPEC_CACHE.read_text())
    assert doc["torchvision"] == nets._torchvision_version(), "stale: run python -m splitinfer.core.nets"
    for name in ("alexnet", "vgg16"):
        assert nets._cached_specs(name) == nets.derive_unit_specs(name) == unit_specs(name)
    monkeypatch.setattr(nets, "_torchvision_version", lambda: "0.0-other")
    assert nets._cached_specs("alexnet") is None  # another torchvision: derived from it instead
    assert unit_specs("alexnet") == nets.derive_unit_specs("alexnet")
