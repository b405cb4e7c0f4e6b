"""PPO's learning, per net: each bundled ``ppo`` policy against the policy its PPO steps began from.

For every net's bundled ``ppo-<net>-5uav.npz``, its start is the bundled imitation policy its meta
names (``ppo_start``) or, for a policy trained by PPO alone, the untrained network PPO began with,
rebuilt from the meta's seed and width (:func:`planner.training.rl.initial_policy`). Both plan the
same held-out test slots (:func:`planner.training.held_out.test_slots`: workload seeds 3000 up,
which no trainer draws or selects by), each its own plan with no search, and are compared paired
(:func:`planner.evaluation.paired.paired`): the means, start minus ppo with its 95 % interval, and
on how many slots ppo was lower. Beside it, from the policy's meta: what trained it, its PPO steps,
the wall time and the command. A second table reads the learning curves of ``docs/learning/``
(each figure's ``.json``, written by the run that drew it): steps, wall time, the curve's first,
lowest and last points beside greedy, greedy+search, the best known plan and the proven bound.

    python -m benchmarks.ppo_learning                       # all nets, 200 slots: a few minutes here
    python -m benchmarks.ppo_learning --nets lenet --slots 40 --no-results

Not a test (tests/test_planner.py holds the claims to a paired interval).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

NETS = ("lenet", "alexnet", "vgg16")
UAVS = 5
LEARNING = Path(__file__).resolve().parents[1] / "docs" / "learning"


def start_of(ppo, scenario):
    """(the policy ``ppo``'s PPO steps began from, its label)."""
    from planner.policy import files
    from planner.training.rl import initial_policy

    name = ppo.meta.get("ppo_start")
    if name:
        return files.load(files.POLICY_DIR / name), f"`{name}` ({files.trained_by_file(name)})"
    return initial_policy(scenario, int(ppo.meta.get("seed", 0)), int(ppo.meta.get("hidden", 64))), \
        f"untrained init (seed {ppo.meta.get('seed', 0)}, PPO alone)"


def ppo_steps_and_wall(meta: dict) -> tuple[int, int, float | None]:
    """A policy's own PPO run: the steps its kept weights had, the run's budget in steps, and the
    run's wall time after imitation (s; None where its meta lacks it)."""
    steps = int(meta["ppo_steps"] if "ppo_steps" in meta else meta.get("steps") or 0)
    if "ppo" in meta:  # PPO after imitation (planner.training.finetune): chunks, the best kept
        return steps, int((meta.get("ppo_tried") or {}).get("steps", steps)), meta.get("ppo_run_s")
    wall = None if meta.get("train_s") is None else float(meta["train_s"]) - float(meta.get("imitation_s") or 0.0)
    return steps, int(meta.get("steps") or steps), wall


def measure(net: str, n_slots: int) -> dict | None:
    """The paired comparison of ``net``'s bundled ppo policy with its start (None without one)."""
    from planner.evaluation.paired import paired
    from planner.policy import files
    from planner.training.held_out import test_slots
    from splitinfer.core.config import resolve_scenario

    scenario = resolve_scenario(overrides={"net": net, "uavs": UAVS})
    path = files.POLICY_DIR / files.bundled_name("ppo", files.signature(scenario))
    if not path.is_file():
        return None
    ppo = files.load(path)
    start, label = start_of(ppo, scenario)
    steps, budget, wall = ppo_steps_and_wall(ppo.meta)
    return {"net": net, "file": path.name, "start": label, "trained_by": files.trained_by(ppo.meta),
            "ppo_steps": steps, "ppo_budget": budget, "ppo_wall_s": wall, "command": ppo.meta.get("command"),
            "paired": paired(start, ppo, test_slots(scenario, n_slots))}


def curves(nets) -> list[dict]:
    """The learning curves of ``docs/learning/`` for ``nets``: each figure's json with its name."""
    out = []
    for net in nets:
        for path in sorted(LEARNING.glob(f"{net}-ppo-*.json")):
            out.append({"figure": path.with_suffix(".png").name, **json.loads(path.read_text())})
    return out


def trend(points: list, tol: float = 0.005, tail: float = 0.2) -> str:
    """How a curve ends: over its last ``tail`` of steps, "still falling" where its last point is
    more than ``tol`` (relative) below the point there, "rising" where above, else "flat"."""
    before = [v for s, v in points if s <= (1 - tail) * points[-1][0]]
    if len(points) < 2 or not before:
        return ""
    last = points[-1][1]
    return "still falling" if last < before[-1] * (1 - tol) else "rising" if last > before[-1] * (1 + tol) else "flat"


def render(rows: list[dict], missing: list[str], figures: list[dict]) -> str:
    from benchmarks._results import table

    def ms(net: str, x: float) -> str:
        return f"{1e3 * x:.4f} ms" if net == "lenet" else f"{x:.4f} s"

    text = ("Each net's bundled `ppo` policy (its own plans, no search) against the policy its PPO steps began "
            "from, on the same held-out test slots (workload seeds 3000 up, which no trainer draws or selects by), "
            "paired: mean queued latency per request, start minus ppo with its 95 % interval (positive: PPO "
            "lowered it), and on how many slots ppo was lower / equal / higher.\n\n")
    body = []
    for r in rows:
        p, net = r["paired"], r["net"]
        lo, hi = (100 * x for x in p["rel_ci95"])
        wall = "not recorded" if r["ppo_wall_s"] is None else f"{r['ppo_wall_s']:,.0f} s"
        body.append([net, f"`{r['file']}`", r["start"], ms(net, p["a_mean_s"]), ms(net, p["b_mean_s"]),
                     f"{100 * p['rel']:+.2f} % ({lo:+.2f} to {hi:+.2f} %)",
                     f"{p['b_lower']} / {p['equal']} / {p['b_higher']} of {p['slots']}",
                     f"{r['ppo_steps']:,} of {r['ppo_budget']:,}", wall, r["trained_by"]])
    text += table(["net", "ppo policy", "start", "start mean", "ppo mean", "start - ppo (95 % interval)",
                   "ppo lower / equal / higher", "PPO steps (kept of run)", "PPO run wall time",
                   "trained by (whole history)"], body)
    for net in missing:
        text += f"\n{net}: no bundled ppo policy (its imitation policy serves); its learning curves are below.\n"
    commands = [f"- {r['net']}: `{r['command']}`" for r in rows if r["command"]]
    if commands:
        text += "\nCommands that trained them (the policy's meta):\n\n" + "\n".join(commands) + "\n"
    if figures:
        text += ("\nLearning curves (`docs/learning/`): the served policy's mean queued latency per request on fixed "
                 "held-out test slots every few thousand PPO steps, beside greedy, greedy+search, the best known "
                 "plan and the proven bound on the same slots. Budgets are steps, runs seeded.\n\n")
        body = []
        for f in figures:
            net, pts, refs = f.get("net", f["figure"].split("-")[0]), f["points"], f["references"]
            wall, kept = f.get("wall_s"), f.get("kept", "")
            kept = f"the {kept:,}-step policy" if isinstance(kept, int) and kept else \
                "the start (no chunk beat it)" if kept == 0 or kept == "imitation" else "the last" if kept else ""
            body.append([f"[{f['figure']}](../docs/learning/{f['figure']})", f["start"],
                         f"{f.get('ppo_steps', pts[-1][0]):,}", kept,
                         "not recorded" if wall is None else f"{wall:,.0f} s", ms(net, pts[0][1]),
                         ms(net, min(v for _, v in pts)), ms(net, pts[-1][1]),
                         *(ms(net, refs[k]) for k in ("greedy", "greedy+search", "best known", "bound")),
                         trend(pts), f.get("budget_note", "")])
        text += table(["figure", "start", "PPO steps", "run kept", "wall time", "first point", "lowest point", "last point",
                       "greedy", "greedy+search", "best known", "bound", "last 20 % of steps", "note"], body)
    return text


def main(argv: list[str] | None = None) -> int:
    from benchmarks._results import Measurement, update_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nets", default=",".join(NETS), help="comma-separated nets")
    ap.add_argument("--slots", type=int, default=200, help="held-out test slots of the paired comparison")
    ap.add_argument("--no-results", action="store_true", help="print only; do not rewrite RESULTS.md")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    nets = [n for n in args.nets.split(",") if n]
    m = Measurement()
    rows, missing = [], []
    for net in nets:
        r = measure(net, args.slots)
        (rows.append(r) if r else missing.append(net))
        if r:
            print(net, json.dumps(r["paired"]))
    text = render(rows, missing, curves(nets))
    print(text)
    if not args.no_results:
        print(update_section("ppo_learning", text, measured=[m.stop()]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
