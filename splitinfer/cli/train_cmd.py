"""``splitinfer train``: train a PPO/A2C planner and save a run folder (policy, config, curve, eval).

``--method dagger`` (:mod:`splitinfer.cli.train_dagger`) trains by DAgger instead, then PPO.
Every training default is written once, in :class:`planner.training.rl.TrainConfig`; the flags
below read theirs from it. Progress: one bar per phase (imitation, cloning, PPO, evaluation) on
stderr. Ctrl-C removes the unfinished run folder.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from splitinfer.cli import train_dagger
from splitinfer.cli.options import add_scenario_options

#: TrainConfig field -> (flag, help); each flag's default is the field's.
FLAGS = {
    "steps": ("--steps", "environment steps of the PPO/A2C phase"),
    "learning_rate": ("--lr", "learning rate"),
    "imitation_slots": ("--imitation-slots", "expert slots for the behaviour-cloning warm start (0 = pure RL)"),
    "bc_epochs": ("--bc-epochs", "behaviour-cloning epochs over the expert's steps"),
    "hidden": ("--hidden", "width of the policy's two hidden layers"),
    "expert_search_moves": ("--expert-moves", "the imitation expert's queue-aware search per slot, in evaluated moves"),
    "eval_episodes": ("--eval-episodes", "fresh episodes for the constraint-respect check after training"),
    "val_slots": ("--val-slots", "held-out slots deciding which checkpoint is kept"),
    "curve_every": ("--curve-every", "environment steps between points of the held-out learning curve"),
    "curve_slots": ("--curve-slots", "held-out slots the learning curve is measured on (0: none)"),
    "keep_every": ("--keep-every", "score the policy on the --val-slots held-out slots every this many steps and "
                                   "keep the best checkpoint (0: keep the last)"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dataclasses import fields

    from planner.training.rl import TrainConfig

    default = {f.name: f.default for f in fields(TrainConfig)}
    add_scenario_options(parser)
    t = parser.add_argument_group("training (defaults: the paper's Table 2; a default LeNet run is about 2 minutes of CPU)")
    t.add_argument("--planner", choices=["ppo", "a2c"], default=default["algo"], help="algorithm")
    t.add_argument("--method", choices=["rl", "dagger"], default="rl",
                   help="rl: imitation warm start, then --steps of PPO/A2C; dagger: DAgger rounds from a start "
                        "policy, then --steps of MaskablePPO (each kept only if it helps on held-out slots)")
    m = t.add_mutually_exclusive_group()
    m.add_argument("--masked", dest="masked", action="store_true", default=default["masked"],
                   help="MaskablePPO with action masks (the default)")
    m.add_argument("--unmasked", dest="masked", action="store_false", help="no masks, as in the paper")
    t.add_argument("--env", choices=["layer", "paper"], default=None,
                   help="MDP: per-layer, or the paper's per-(layer, UAV) one (default: layer; paper with --unmasked)")
    for name, (flag, help_text) in FLAGS.items():
        t.add_argument(flag, dest=name, type=type(default[name]), default=default[name], help=help_text,
                       metavar=flag.lstrip("-").upper().replace("-", "_"))
    t.add_argument("--expert", choices=["search", "milp"], default=default["expert"],
                   help="imitation expert: greedy + queue-aware search, or also the flow MILP's placement (slower)")
    t.add_argument("--expert-cache", type=Path, default=None, metavar="FILE.npz",
                   help="keep the expert's steps in this file, and reuse them when it exists (same scenario and expert)")
    t.add_argument("--curve-cache", type=Path, default=None, metavar="FILE.json",
                   help="keep the learning curve's reference lines (greedy, search, bound) in this file, and reuse "
                        "them when it holds this scenario and slot count")
    t.add_argument("--roster", metavar="LO-HI", help="train over rosters of LO..HI UAVs (joins/leaves)")
    t.add_argument("--out", default=str(TrainConfig.__dataclass_fields__["out"].default_factory()),
                   help="parent folder of the run folder")
    t.add_argument("--bundle", action="store_true", help="also install the policy among the bundled ones")
    train_dagger.add_arguments(t)
    parser.add_argument("--json", action="store_true", help="print the evaluation as JSON")


def _check(args: argparse.Namespace):
    from splitinfer.core.errors import UserError

    if args.steps < 1:
        raise UserError("--steps must be >= 1")
    if args.hidden < 1:
        raise UserError("--hidden must be >= 1")
    if args.bc_epochs < 0 or args.imitation_slots < 0 or args.eval_episodes < 1:
        raise UserError("--bc-epochs and --imitation-slots must be >= 0, --eval-episodes >= 1")
    if args.expert_search_moves < 0:
        raise UserError("--expert-moves must be >= 0")
    if args.curve_every < 1 or args.curve_slots < 0 or args.keep_every < 0:
        raise UserError("--curve-every must be >= 1, --curve-slots and --keep-every >= 0")
    if not args.roster:
        return None
    lo, _, hi = args.roster.partition("-")
    if not (lo.isdigit() and hi.isdigit()) or int(lo) > int(hi):
        raise UserError(f"--roster takes LO-HI, e.g. 3-6, got {args.roster!r}")
    return int(lo), int(hi)


def run(args: argparse.Namespace) -> int:
    import shutil
    import sys
    import time
    from pathlib import Path

    from splitinfer.cli.options import make_folder, scenario_from_args
    from splitinfer.cli.train_progress import PhaseBars
    from splitinfer.core.errors import UserError
    from splitinfer.core.extras import require

    require("training", "stable_baselines3", "sb3_contrib", "gymnasium")
    scenario = scenario_from_args(args)
    if args.method == "dagger":
        return train_dagger.run(args, scenario)
    env = args.env or ("layer" if args.masked or args.planner == "a2c" else "paper")
    if args.planner == "a2c" and args.masked:
        args.masked = False  # SB3's A2C has no masks: trained unmasked, served with masks
    roster = _check(args)
    if args.bundle and env != "layer":
        raise UserError("only per-layer policies are served by the planners; --bundle needs --env layer")

    from planner.policy import files
    from planner.training.plateau import plateau_step
    from planner.training.rl import TrainConfig, evaluate_policy_env, train

    cfg = TrainConfig(scenario, algo=args.planner, masked=args.masked, env=env, steps=args.steps,
                      seed=scenario.seed, learning_rate=args.learning_rate, imitation_slots=args.imitation_slots,
                      roster=roster, eval_episodes=args.eval_episodes, out=Path(args.out), val_slots=args.val_slots,
                      expert_search_moves=args.expert_search_moves, bc_epochs=args.bc_epochs, expert=args.expert,
                      hidden=args.hidden, expert_cache=args.expert_cache, curve_every=args.curve_every,
                      curve_slots=args.curve_slots, command=train_dagger.command_line(),
                      curve_cache=args.curve_cache, keep_every=args.keep_every)
    tag = f"{args.planner}-{'masked' if args.masked else 'unmasked'}-{env}"
    run_dir = Path(args.out) / f"{time.strftime('%Y%m%d-%H%M%S')}-{tag}-{scenario.net}-{scenario.uavs}uav-s{scenario.seed}"
    make_folder(run_dir)
    try:
        with PhaseBars() as bars:
            result = train(cfg, run_dir, bars.update)
            (run_dir / "args.json").write_text(json.dumps({k: v for k, v in vars(args).items()
                                                           if not k.startswith("_")}, indent=2, default=str))
            model = result["model"]
            evals = {"policy": evaluate_policy_env(cfg, model, cfg.eval_episodes, masked=cfg.masked,
                                                   progress=bars.update)}
            if not cfg.masked and env == "layer":
                bars.next_pass("evaluation served with masks")
                evals["served_with_masks"] = evaluate_policy_env(cfg, model, cfg.eval_episodes, masked=True,
                                                                 progress=bars.update)
    except KeyboardInterrupt:
        if run_dir.exists():
            shutil.rmtree(run_dir, ignore_errors=True)
            print(f"splitinfer train: removed the unfinished run folder {run_dir}", file=sys.stderr)
        raise
    import csv

    with open(run_dir / "reward_curve.csv") as f:
        curve = [(int(r["timestep"]), float(r["episode_return"]), int(r["episode_length"])) for r in csv.DictReader(f)]
    out = {"run_dir": str(run_dir), "train_s": result["train_s"], "imitation_s": result["meta"]["imitation_s"],
           "episodes": result["episodes"], "plateau_step": plateau_step(curve),
           "final_return": result["final_return"], "bc_accuracy": result["meta"].get("bc_accuracy"), **evals}
    (run_dir / "eval.json").write_text(json.dumps(out, indent=2))
    if args.bundle:
        dest = files.POLICY_DIR / files.bundled_name(args.planner, files.signature(scenario))
        dest.parent.mkdir(exist_ok=True)
        shutil.copy(run_dir / "policy.npz", dest)
        out["bundled"] = str(dest)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print_result(out, evals, f"train {tag} on {scenario.net}, {scenario.uavs} UAVs", cfg)
    return 0


def print_result(out: dict, evals: dict, title: str, cfg) -> None:
    from splitinfer.core.report import print_table

    rows = [["run folder", out["run_dir"]],
            ["wall time", f"{out['train_s']:.0f} s ({out['imitation_s']:.0f} s imitation warm start)"],
            ["training episodes", f"{out['episodes']:,} over {cfg.steps:,} steps"]]
    if out["bc_accuracy"] is not None:
        rows.append(["expert's actions copied (imitation)", f"{100 * out['bc_accuracy']:.1f} %"])
    rows.append(["return flat (within its noise) from",
                 "not reached (fewer than 20 episodes, or still moving at the end)" if out["plateau_step"] is None
                 else f"step {out['plateau_step']:,}"])
    if out["final_return"] is not None:
        rows.append(["mean return, last 10 % of episodes", f"{out['final_return']:.3f}"])
    for name, ev in evals.items():
        rows.append([f"{name}: requests respecting constraints",
                     f"{100 * ev['respect_requests']:.2f} % of {ev['requests']} ({ev['episodes']} episodes)"])
        rows.append([f"{name}: steps respecting constraints", f"{100 * ev['respect_steps']:.2f} %"])
        rows.append([f"{name}: mean return (deterministic)", f"{ev['mean_return']:.3f}"])
    if "bundled" in out:
        rows.append(["installed as bundled policy", out["bundled"]])
    print_table(title, ["", "value"], rows)
