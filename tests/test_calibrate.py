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
    from splitinfer.core.costs import net_profile

    layers = time_layers("lenet", min_passes=3, budget_s=0.01)
    assert [l.index for l in layers] == [c.index for c in net_profile("lenet").layers]
    assert all(l.seconds > 0 and l.passes >= 3 for l in layers)
    # conv1 (352,800 mults) really takes longer than fc3 (840 mults) on any host
    assert layers[0].seconds > layers[-1].seconds


def test_calibrate_writes_a_device_kind_toml_and_measures_a_peer(tmp_path):
    out = tmp_path / "host.toml"
    r = cli("calibrate", "--nets", "lenet", "--passes", "3", "--name", "this-host", "--memory-mib", "64",
            "--device-file", str(out))
    assert r.returncode == 0, r.stderr
    kind = tomllib.loads(out.read_text())["device_kinds"]["this-host"]
    assert kind["memory_bytes"] == 64 << 20 and kind["mults_per_s"] > 0
    assert "error" in r.stdout and "lenet:5" in r.stdout
    assert "Mbit/s" in r.stdout and "per message" in r.stdout  # measured through a real echo process


def test_calibrate_bad_input_is_one_line():
    r = cli("calibrate", "--nets", "resnet")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_a_calibrated_kind_is_what_devices_and_config_run_on(tmp_path):
    import json

    kind = tmp_path / "laptop.toml"
    kind.write_text("[device_kinds.laptop]\nmults_per_s = 2.5e9\nmemory_bytes = 1000000\n")
    for flags in (["--devices", f"{kind},rpi-256"], ["--config", str(kind)]):
        r = cli("scenario", "--net", "lenet", "--uavs", "2", *flags, "--json")
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["custom_kinds"] == [{"name": "laptop", "mults_per_s": 2.5e9, "memory_bytes": 1000000}]
        assert s["devices"][0] == "laptop"
    bad = tmp_path / "bad.toml"
    bad.write_text("[device_kinds.x]\nmults_per_s = -1\nmemory_bytes = 5\n")
    r = cli("scenario", "--devices", str(bad))
    assert r.returncode == 2 and "mults_per_s > 0" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_swarm_runs_on_a_calibrated_kind(tmp_path):
    """Spawned workers get the kind as a file and throttle to its e_i."""
    import json

    kind = tmp_path / "slowpi.toml"
    kind.write_text("[device_kinds.slowpi]\nmults_per_s = 1e8\nmemory_bytes = 10000000\n")
    out = tmp_path / "run.json"
    r = cli("launch", "--net", "lenet", "--uavs", "2", "--hot-cells", "1", "--devices", str(kind), "--requests", "3",
            "--slots", "1", "--slot-s", "0.1", "--planner", "greedy", "--time-dilation", "1", "--record", str(out),
            timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(out.read_text())
    assert {w["device"] for w in d["config"]["workers"].values()} == {"slowpi"}
    for rec in d["requests"]:
        for h in rec["hops"]:
            if h["k"] == "cpu":  # throttled to 1e8 mults/s, not to any built-in kind's speed
                from splitinfer.core.costs import net_profile

                mults = sum(net_profile("lenet").layers[j - 1].mults for j in h["layers"])
                assert h["end"] - h["start"] >= mults / 1e8 * 0.999
