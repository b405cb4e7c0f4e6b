"""The held-out learning curve of a training run (``learning_curve.csv`` and ``.png``).

Every ``every`` environment steps the served policy (numpy, masked argmax, no search) plans a
fixed set of held-out slots (:func:`planner.training.held_out.test_slots`: slots as ``splitinfer
plan`` plays them, from workload seeds no trainer draws or selects by) and its mean queued
latency per request is recorded. Beside it, on the same slots: ``greedy``, ``greedy+search``,
the best known plan (per slot the better of ``search`` and ``greedy+search``) and the proven
lower bound (:func:`planner.planners.best_known.free_bound_s`). Budgets are steps and counts, so a
seeded run draws the same curve on any machine.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from planner.policy.serving import served_total

#: reference lines of the figure, in the order they are drawn
REFERENCES = ("greedy", "greedy+search", "best known", "bound")


def mean_latency(policy, slots) -> float:
    """Mean queued latency per request of ``policy``'s own plans of ``slots`` (seconds)."""
    return sum(served_total(policy, st) for st in slots) / max(sum(len(st.requests) for st in slots), 1)


def references(scenario, slots, progress=None, cache: Path | None = None) -> dict:
    """Mean queued latency per request on ``slots`` of greedy, greedy+search, the best known plan
    and the proven bound (see the module docstring). ``cache``: a json file keeping them per
    scenario and slot count, reused when it holds this pair (the search takes seconds a VGG16 slot)."""
    key = json.dumps([scenario.to_json(), len(slots)], sort_keys=True)
    kept = json.loads(Path(cache).read_text()) if cache is not None and Path(cache).is_file() else {}
    if key in kept:
        return kept[key]
    refs = measure_references(scenario, slots, progress)
    if cache is not None:
        Path(cache).write_text(json.dumps({**kept, key: refs}))
    return refs


def measure_references(scenario, slots, progress=None) -> dict:
    """:func:`references`, measured."""
    from planner.planners.best_known import free_bound_s
    from planner.planners.registry import make_planner
    from planner.solvers.scoring import QueuedScorer

    planners = {n: make_planner(n, scenario) for n in ("greedy", "greedy+search", "search")}
    totals = {n: 0.0 for n in (*planners, "best known", "bound")}
    for k, st in enumerate(slots):
        got = {}
        for name, planner in planners.items():
            plan = planner.plan(st)
            got[name] = QueuedScorer(st, plan.positions).total(plan.routes)
            totals[name] += got[name]
        totals["best known"] += min(got["search"], got["greedy+search"])
        totals["bound"] += free_bound_s(st) * len(st.requests)
        if progress:
            progress("references", k + 1, len(slots))
    n = max(sum(len(st.requests) for st in slots), 1)
    return {name: totals[name] / n for name in REFERENCES}


def callback(slots, every: int, to_policy, points: list):
    """An SB3 callback appending ``(env steps, mean latency)`` of ``to_policy(model)`` on ``slots``
    to ``points`` at the start and every ``every`` steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class HeldOut(BaseCallback):
        def _on_training_start(self) -> None:
            self.next = self.num_timesteps
            self._measure()

        def _measure(self) -> None:
            points.append((self.num_timesteps, mean_latency(to_policy(self.model), slots)))
            self.next = self.num_timesteps + every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self._measure()
            return True

        def _on_training_end(self) -> None:
            if points[-1][0] != self.num_timesteps:
                self._measure()

    return HeldOut()


def write(run_dir: Path, points: list, refs: dict, title: str, start: str, unit_ms: bool,
          about: dict | None = None) -> None:
    """``learning_curve.csv`` (steps, policy, each reference), ``learning_curve.json`` (also
    ``about`` the run: its steps, wall time, seed, command) and the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    with open(run_dir / "learning_curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "policy_mean_s", *(r.replace(" ", "_") + "_s" for r in REFERENCES)])
        for step, value in points:
            w.writerow([step, value, *(refs[r] for r in REFERENCES)])
    (run_dir / "learning_curve.json").write_text(json.dumps({"points": points, "references": refs,
                                                             "start": start, **(about or {})}, indent=1))
    scale, unit = (1e3, "ms") if unit_ms else (1.0, "s")
    fig, ax = plt.subplots(figsize=(8, 4.5))
    t = np.array([p[0] for p in points], float)
    ax.plot(t, scale * np.array([p[1] for p in points]), "o-", color="tab:blue", lw=2, ms=3,
            label=f"policy (served, no search); start: {start}")
    styles = {"greedy": ("tab:green", "--"), "greedy+search": ("tab:olive", "-."),
              "best known": ("black", "-"), "bound": ("tab:gray", ":")}
    for name in REFERENCES:
        color, ls = styles[name]
        ax.axhline(scale * refs[name], color=color, ls=ls, lw=1.4, label=f"{name} ({scale * refs[name]:.4g} {unit})")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"mean queued latency per request ({unit})\non fixed held-out slots", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(run_dir / "learning_curve.png", dpi=120)
    plt.close(fig)


def publish(run_dir: Path, dest: Path, about: dict | None = None) -> None:
    """Copy a run's learning curve (csv, figure, json) to ``dest`` (a path without suffix, e.g.
    ``docs/learning/lenet-ppo-from-scratch``), its json extended by ``about``."""
    import shutil

    run_dir, dest = Path(run_dir), Path(dest)
    for suffix in (".csv", ".png"):
        shutil.copy(run_dir / f"learning_curve{suffix}", dest.with_suffix(suffix))
    doc = json.loads((run_dir / "learning_curve.json").read_text())
    dest.with_suffix(".json").write_text(json.dumps({**doc, **(about or {})}, indent=1))
