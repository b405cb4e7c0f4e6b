"""What the performance benchmarks measure, checked on made-up data: training_speed's time to plateau
and peak_fidelity's verdicts (the timings themselves live in the benchmarks, never here)."""
from __future__ import annotations

import importlib

import pytest


def _load(name: str):
    return importlib.import_module(f"benchmarks.{name}")


@pytest.fixture(scope="module")
def training_speed():
    return _load("training_speed")


@pytest.fixture(scope="module")
def peak_fidelity():
    return _load("peak_fidelity")


def _curve(knee: int, noise: float = 0.0, steps: int = 80_000, every: int = 20):
    """Episode returns rising linearly from -10 to -5 until ``knee`` steps, flat after (seeded noise)."""
    import numpy as np

    rng = np.random.default_rng(0)
    return [(s, -10 + 5 * min(s, knee) / knee + noise * rng.standard_normal(), every)
            for s in range(every, steps + 1, every)]


def test_plateau_is_where_the_moving_mean_stops_gaining(training_speed):
    plateau = training_speed.plateau
    # 200 episodes of 20 steps: the moving mean lags 4,000 steps behind the curve's knee
    for knee in (20_000, 40_000):
        s = plateau(_curve(knee), window=200, span=16_384, tol=0.01)
        assert s is not None and knee - 16_384 < s <= knee + 4_000 + 2048, (knee, s)  # on a 2048-step grid
    assert plateau(_curve(40_000, noise=0.3), window=200, span=16_384, tol=0.01) > 20_000  # noise: no early stop
    assert plateau(_curve(200_000)) is None  # still improving (0.4 a span, over 1 %) at the end: no plateau
    assert plateau(_curve(20_000)[:50]) is None  # fewer episodes than the window


def test_the_plateau_stopper_tests_each_step_once_and_finds_the_same_step(training_speed):
    curve = _curve(30_000)
    full = training_speed.plateau(curve, window=200, span=16_384, tol=0.01)
    found, s = None, 2048
    for end in range(2048, 80_001, 2048):  # the rollouts of a run, the curve growing as it goes
        part = [c for c in curve if c[0] <= end]
        found, s = training_speed._first_flat(part, 200, 16_384, 0.01, 2048, s)
        if found is not None:
            break
    assert found == full and end < 80_000  # known span steps after it began, not at the end


def test_peak_fidelity_verdicts_and_the_models_agreement(peak_fidelity):
    def probe(rate, sustained, p99, pred, ratio):
        return {"rate": rate, "requests": 100, "sustained": sustained, "p99_s": p99, "predicted_p99_s": pred,
                "failed": 0, "ratio_median": ratio, "ratio_p95": ratio * 1.1}

    ok = {"dilation_asked": "auto", "peak": {"latency_bound_s": 0.01, "probes": [
        probe(400, True, 0.003, 0.003, 1.001), probe(800, False, 0.012, 0.0119, 1.002)]},
          "at_peak": [probe(400, True, 0.003, 0.003, r) for r in (1.001, 1.03, 1.002)]}
    s = peak_fidelity.summary(ok)
    assert s["verdict"] == "PASS" and s["median"] == pytest.approx(1.002) and s["median_range"] == (1.001, 1.03)
    assert "agrees with every one of the 2 probes" in peak_fidelity.agreement(ok)
    slow = {"dilation_asked": "1", "peak": {"latency_bound_s": 0.01, "probes": [
        probe(400, True, 0.005, 0.003, 1.4), probe(800, False, 0.014, 0.004, 1.8)]},
            "at_peak": [probe(400, True, 0.005, 0.003, 1.4)]}
    assert peak_fidelity.summary(slow)["verdict"] == "outside band"  # a fixed F is shown, not judged
    assert "disagrees at 1 of 2 probes: 800/s" in peak_fidelity.agreement(slow)
    assert peak_fidelity.summary({**slow, "dilation_asked": "auto"})["verdict"] == "FAIL"
