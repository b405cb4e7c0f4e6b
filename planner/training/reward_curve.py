"""The reward-curve figure of a training run (``reward_curve.png``), made to be read by people.

What it shows: each training episode's return (one slot, ``splitinfer/Layer-v0``: minus the
slot's summed queued latency in units of one request's compute on the fastest UAV), their
rolling mean and 10-90 % band; the greedy and random planners' mean return on fresh slots of the
same scenario (the paper's heuristic and the floor) as horizontal lines; where PPO started
(from the imitation warm start, or from scratch) and the step from which the return is flat
(:mod:`planner.training.plateau`) as vertical lines.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def baseline_returns(scenario, names=("greedy", "random"), episodes: int = 200, seed: int = 50_000,
                     progress=None) -> dict:
    """Mean Layer-env return of each planner over the same fresh random slots (what the curve is in)."""
    from planner.evaluation.episodes import sample_slot
    from planner.planners.registry import make_planner
    from planner.training.imitation import replay

    out = {}
    for name in names:
        planner = make_planner(name, scenario)
        total = 0.0
        for ep in range(episodes):
            state = sample_slot(scenario, np.random.default_rng([seed, ep]))
            total += sum(step[-1] for step in replay(state, planner.plan(state)))
            if progress:
                progress("baselines", len(out) * episodes + ep + 1, len(names) * episodes)
        out[name] = total / episodes
    return out


def write_figure(curve: list[tuple[int, float, int]], path: Path, title: str, baselines: dict | None = None,
                 plateau: int | None = None, warm_start: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    if curve:
        t = np.array([c[0] for c in curve], float)
        r = np.array([c[1] for c in curve], float)
        ax.plot(t, r, ".", ms=1.5, alpha=0.25, color="tab:blue", label="one training episode (one slot)")
        k = max(1, min(len(r), max(20, len(r) // 40)))
        if len(r) >= k:
            windows = np.lib.stride_tricks.sliding_window_view(r, k)
            tm = t[k - 1:]
            ax.fill_between(tm, np.percentile(windows, 10, axis=1), np.percentile(windows, 90, axis=1),
                            color="tab:blue", alpha=0.15, label=f"10-90 % of the last {k} episodes")
            ax.plot(tm, windows.mean(axis=1), color="tab:blue", lw=2, label=f"mean of the last {k} episodes")
        lo, hi = np.percentile(r, [1, 99])
        values = [lo, hi, *(baselines or {}).values()]
        pad = 0.08 * (max(values) - min(values) or 1.0)
        ax.set_ylim(min(values) - pad, max(values) + pad)
    styles = {"greedy": ("tab:green", "--"), "random": ("tab:red", ":")}
    for name, value in (baselines or {}).items():
        color, ls = styles.get(name, ("tab:gray", "-."))
        ax.axhline(value, color=color, ls=ls, lw=1.5, label=f"{name} planner, mean over fresh slots ({value:.2f})")
    ax.axvline(0, color="black", lw=1, ls="-")
    ax.annotate(warm_start or "PPO from scratch", xy=(0, 1), xycoords=("data", "axes fraction"),
                xytext=(4, -4), textcoords="offset points", va="top", fontsize=8)
    if plateau is not None:
        ax.axvline(plateau, color="tab:purple", lw=1.2, ls="--",
                   label=f"return flat (within its noise) from step {plateau:,}")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("environment steps (PPO phase)")
    ax.set_ylabel("episode return\n(- slot latency / one request on the fastest UAV)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
