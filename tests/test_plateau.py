"""The plateau detector on curves whose knee is known: noise alone must not hide a plateau, and a
curve still rising at its end must not get one."""
from __future__ import annotations

import numpy as np

from planner.training.plateau import plateau_step

STEPS, EVERY, NOISE = 150_000, 50, 10.0  # an episode every 50 steps, returns with a spread of 10


def curve(level, seed: int = 0) -> list[tuple[int, float, int]]:
    """(timestep, return, length) per episode: ``level(step)`` plus Gaussian noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(EVERY, STEPS + 1, EVERY)
    return [(int(s), float(level(s) + NOISE * rng.standard_normal()), EVERY) for s in t]


def test_a_noisy_curve_that_flattens_at_a_knee_plateaus_just_after_it():
    knee = 30_000
    for seed in range(3):
        s = plateau_step(curve(lambda t: 100.0 * min(t, knee) / knee, seed))
        # a window (300 episodes, 15,000 steps) from s on averages within 2 % of the final level:
        # s is a few thousand steps before the knee at the earliest, and within a window after it
        assert s is not None and knee - 6_000 <= s <= knee + 15_000, (seed, s)


def test_a_curve_still_rising_at_its_end_has_no_plateau():
    for seed in range(3):
        assert plateau_step(curve(lambda t: 100.0 * t / STEPS, seed)) is None


def test_noise_around_a_flat_level_plateaus_at_the_first_window():
    s = plateau_step(curve(lambda t: 50.0))
    assert s is not None and s <= 20_000, s


def test_too_few_episodes_have_no_plateau():
    assert plateau_step(curve(lambda t: 50.0)[:19]) is None


def test_a_curve_that_climbs_again_late_has_no_plateau_before_the_climb():
    s = plateau_step(curve(lambda t: 100.0 + 30.0 * max(0, t - 75_000) / 75_000))
    assert s is None or s > 140_000, s
