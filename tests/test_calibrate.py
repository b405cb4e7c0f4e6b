"""splitinfer calibrate: real layer timings, the fitted e_i, the transport to a real peer process."""
from __future__ import annotations

import tomllib

import pytest

from conftest import cli


def test_fitted_rate_reproduces_the_measured_total_and_reports_per_layer_error():
    from splitinfer.calibrate import LayerTime, fit_rate

    layers = [LayerTime("x", 1, "a", 1000, 2e-6, 5), LayerTime("x", 2, "b", 3000, 2e-6, 5)]
    e = fit_rate(layers)
    assert sum(l.mults / e for l in layers) == pytest.approx(sum(l.seconds for l in layers), rel=1e-12)
    assert layers[0].error(e) == pytest.approx(-0.5) and layers[1].error(e) == pytest.approx(0.5)


def test_layers_are_timed_for_real():
    from splitinfer.calibrate import time_layers
    from splitinfer.costs import net_profile

    layers = time_layers("lenet", min_passes=3, budget_s=0.01)
    assert [l.index for l in layers] == [c.index for c in net_profile("lenet").layers]
    assert all(l.seconds > 0 and l.passes >= 3 for l in layers)
    # conv1 (352,800 mults) really takes longer than fc3 (840 mults) on any host
    assert layers[0].seconds > layers[-1].seconds


def test_calibrate_writes_a_device_kind_toml_and_measures_a_peer(tmp_path):
    out = tmp_path / "host.toml"
    r = cli("calibrate", "--nets", "lenet", "--passes", "3", "--name", "this-host", "--memory-mib", "64",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    kind = tomllib.loads(out.read_text())["device_kinds"]["this-host"]
    assert kind["memory_bytes"] == 64 << 20 and kind["mults_per_s"] > 0
    assert "error" in r.stdout and "lenet:5" in r.stdout
    assert "Mbit/s" in r.stdout and "per message" in r.stdout  # measured through a real echo process


def test_calibrate_bad_input_is_one_line():
    r = cli("calibrate", "--nets", "resnet")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
