"""``splitinfer train``: train a PPO/A2C planner and save a run folder (policy, config, curve, eval)."""
from __future__ import annotations

import argparse
import json

from planner.budgets import SEARCH_MOVES
from splitinfer.cli.options import add_scenario_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_options(parser, net_default="lenet")
    t = parser.add_argument_group("training (defaults: the paper's Table 2)")
    t.add_argument("--planner", choices=["ppo", "a2c"], default="ppo", help="algorithm")
    m = t.add_mutually_exclusive_group()
    m.add_argument("--masked", dest="masked", action="store_true", default=True,
                   help="MaskablePPO with action masks (default)")
    m.add_argument("--unmasked", dest="masked", action="store_false", help="no masks, as in the paper")
    t.add_argument("--env", choices=["layer", "paper"], default=None,
                   help="MDP: per-layer (default) or the paper's per-(layer, UAV) one (default when --unmasked)")
    t.add_argument("--steps", type=int, default=200_000, help="environment steps")
    t.add_argument("--lr", type=float, default=2.5e-4, help="learning rate")
    t.add_argument("--imitation-slots", type=int, default=600,
                   help="expert slots for the behaviour-cloning warm start (0 = pure RL)")
    t.add_argument("--bc-epochs", type=int, default=30, help="behaviour-cloning epochs over the expert's steps")
    t.add_argument("--expert", choices=["search", "milp"], default="search",
                   help="imitation expert: greedy + queue-aware search, or also the flow MILP's placement (slower)")
    t.add_argument("--expert-moves", type=int, default=SEARCH_MOVES,
                   help="the imitation expert's queue-aware search per slot, in evaluated moves")
    t.add_argument("--roster", metavar="LO-HI", help="train over rosters of LO..HI UAVs (joins/leaves)")
    t.add_argument("--eval-episodes", type=int, default=1000, help="episodes for the constraint-respect check")
    t.add_argument("--out", default="runs", help="parent folder of the run folder")
    t.add_argument("--bundle", action="store_true", help="also install the policy among the bundled ones")
    parser.add_argument("--json", action="store_true", help="print the evaluation as JSON")


def run(args: argparse.Namespace) -> int:
    import shutil
    import sys
    import time
    from pathlib import Path

    from splitinfer.cli.options import scenario_from_args
    from splitinfer.errors import UserError

    scenario = scenario_from_args(args)
    env = args.env or ("layer" if args.masked or args.planner == "a2c" else "paper")
    if args.planner == "a2c" and args.masked:
        args.masked = False  # SB3's A2C has no masks: trained unmasked, served with masks
    if args.steps < 1:
        raise UserError("--steps must be >= 1")
    if args.bc_epochs < 0:
        raise UserError("--bc-epochs must be >= 0")
    if not args.expert_moves >= 0:
        raise UserError("--expert-moves must be >= 0")
    roster = None
    if args.roster:
        lo, _, hi = args.roster.partition("-")
        if not (lo.isdigit() and hi.isdigit()) or int(lo) > int(hi):
            raise UserError(f"--roster takes LO-HI, e.g. 3-6, got {args.roster!r}")
        roster = (int(lo), int(hi))

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from planner import policy_io
    from planner.training import TrainConfig, evaluate_policy_env, plateau_step, train

    cfg = TrainConfig(scenario, algo=args.planner, masked=args.masked, env=env, steps=args.steps,
                      seed=scenario.seed, learning_rate=args.lr, imitation_slots=args.imitation_slots,
                      roster=roster, eval_episodes=args.eval_episodes, out=Path(args.out),
                      expert_search_moves=args.expert_moves, bc_epochs=args.bc_epochs, expert=args.expert)
    tag = f"{args.planner}-{'masked' if args.masked else 'unmasked'}-{env}"
    run_dir = Path(args.out) / f"{time.strftime('%Y%m%d-%H%M%S')}-{tag}-{scenario.net}-{scenario.uavs}uav-s{scenario.seed}"
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), transient=True, console=_stderr()) as bar:
        task = bar.add_task("training", total=args.steps)

        def progress(done, total, what="training"):
            bar.update(task, completed=done, description=what)

        result = train(cfg, run_dir, progress)
    (run_dir / "args.json").write_text(json.dumps({k: v for k, v in vars(args).items() if not k.startswith("_")},
                                                  indent=2, default=str))
    print(f"evaluating over {args.eval_episodes} episodes ...", file=sys.stderr)
    model = result["model"]
    evals = {"policy": evaluate_policy_env(cfg, model, args.eval_episodes, masked=cfg.masked)}
    if not cfg.masked and env == "layer":
        evals["served_with_masks"] = evaluate_policy_env(cfg, model, args.eval_episodes, masked=True)
    import csv

    with open(run_dir / "reward_curve.csv") as f:
        curve = [(int(r["timestep"]), float(r["episode_return"]), int(r["episode_length"])) for r in csv.DictReader(f)]
    out = {"run_dir": str(run_dir), "train_s": result["train_s"], "episodes": result["episodes"],
           "plateau_step": plateau_step(curve), "final_return": result["final_return"],
           "bc_accuracy": result["meta"].get("bc_accuracy"), **evals}
    (run_dir / "eval.json").write_text(json.dumps(out, indent=2))
    if args.bundle:
        if env != "layer":
            raise UserError("only per-layer policies are served by the planners; --bundle needs --env layer")
        dest = policy_io.POLICY_DIR / policy_io.bundled_name(args.planner, policy_io.signature(scenario))
        dest.parent.mkdir(exist_ok=True)
        shutil.copy(run_dir / "policy.npz", dest)
        out["bundled"] = str(dest)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    from splitinfer.report import print_table

    rows = [[k, f"{v:.4f}" if isinstance(v, float) else str(v)] for k, v in out.items() if not isinstance(v, dict)]
    for name, ev in evals.items():
        rows.append([f"{name}: requests respecting constraints",
                     f"{100 * ev['respect_requests']:.2f} % of {ev['requests']} ({ev['episodes']} episodes)"])
        rows.append([f"{name}: steps respecting constraints", f"{100 * ev['respect_steps']:.2f} %"])
    print_table(f"train {tag} on {scenario.net}, {scenario.uavs} UAVs", ["what", "value"], rows)
    return 0


def _stderr():
    from rich.console import Console

    return Console(stderr=True)
