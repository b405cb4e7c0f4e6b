"""``splitinfer train --method dagger``: DAgger rounds from a start policy, then PPO steps.

``--rounds 0`` skips DAgger: PPO from the start policy (by default the bundled imitation policy)
alone. Either way the start and the kept policy are compared, paired, on ``--test-slots`` held-out
slots no trainer draws or selects by (:func:`planner.training.held_out.test_slots`), and the
held-out learning curve (``learning_curve.png``) is drawn over the PPO steps.

The rounds are :func:`planner.training.dagger.train` (the policy plans, the expert finishes the slot from
its decisions, labels aggregate, the network is refitted; the round with the lowest mean queued
total on held-out slots is kept); then ``--steps`` MaskablePPO steps on the kept policy
(:func:`planner.training.finetune.finetune`, kept only where they lower the held-out total; ``--steps 0``
skips them). One run folder: ``policy.npz`` (``--policy RUN_DIR`` serves it), each round's
policy, the labels (``cache/``), ``history.json``, ``args.json`` and ``eval.json``.

``python -m splitinfer.cli.train_dagger`` (:func:`main`) runs the rounds alone, or refits a fresh
network to a run's cached labels, with the scenario options of ``splitinfer plan``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path


def add_arguments(t) -> None:
    """The DAgger flags, in the ``train`` command's training group."""
    t.add_argument("--rounds", type=int, default=3, help="--method dagger: DAgger rounds (0: PPO from the start policy alone)")
    t.add_argument("--test-slots", type=int, default=200,
                   help="--method dagger: held-out slots of the paired comparison of the start and kept policies")
    t.add_argument("--ppo-lr", type=float, default=2e-5, help="--method dagger: learning rate of the PPO steps")
    t.add_argument("--ppo-temperature", type=float, default=1.0,
                   help="--method dagger: divide the start policy's logits by this before PPO (more exploration; "
                        "the served argmax policy starts unchanged)")
    t.add_argument("--ppo-chunk", type=int, default=16_384,
                   help="--method dagger: PPO steps between held-out scores (the curve's points; the best is kept)")
    t.add_argument("--round-slots", type=int, default=200, help="--method dagger: slots the policy plans per round")
    t.add_argument("--start", type=Path, default=None, metavar="POLICY",
                   help="--method dagger: policy the first round rolls out (a .npz or run folder; default: the "
                        "bundled imitation policy)")
    t.add_argument("--student", choices=["mlp", "mlp-future", "mlp-sim"], default="mlp-future",
                   help="--method dagger: the network fitted (mlp-future also sees the slot's coming requests, "
                        "mlp-sim also each UAV's cost under the cost model's queues)")
    t.add_argument("--slots-from", choices=["random", "workload"], default="random",
                   help="--method dagger: random slots, or slots as `splitinfer plan` plays them (other seeds)")


def check(args: argparse.Namespace) -> None:
    from splitinfer.core.errors import UserError

    if args.planner != "ppo" or not args.masked or (args.env or "layer") != "layer":
        raise UserError("--method dagger trains masked ppo policies on the layer env (no --planner a2c, --unmasked, --env paper)")
    if args.roster:
        raise UserError("--method dagger trains one roster; --roster is for --method rl")
    if args.rounds < 0 or args.round_slots < 1 or args.test_slots < 2 or args.ppo_chunk < 1:
        raise UserError(f"--rounds must be >= 0, --round-slots and --ppo-chunk >= 1, --test-slots >= 2; got "
                        f"{args.rounds}, {args.round_slots}, {args.ppo_chunk}, {args.test_slots}")
    if args.rounds == 0 and args.steps == 0:
        raise UserError("--rounds 0 --steps 0 trains nothing")
    if args.steps < 0 or args.hidden < 1 or args.bc_epochs < 1 or args.val_slots < 1 or args.expert_search_moves < 0:
        raise UserError("--method dagger needs --steps >= 0, --hidden, --bc-epochs and --val-slots >= 1, "
                        "--expert-moves >= 0")


def run(args: argparse.Namespace, scenario) -> int:
    from splitinfer.cli.options import make_folder
    from splitinfer.core.errors import UserError

    from planner.policy import files
    from planner.policy.networks import NumpyPolicy
    from planner.policy.serving import resolve
    from planner.training import dagger
    from planner.training.finetune import finetune
    from planner.evaluation.paired import describe, paired
    from planner.training import learning_curve
    from planner.training.held_out import mean_total, test_slots

    check(args)
    path, start = resolve("imitation", scenario, args.start)
    if not isinstance(start, NumpyPolicy):
        raise UserError(f"--method dagger needs a start policy trained for this scenario ({path.name} is an any-swarm "
                        "policy): train one with --method rl and pass --start RUN_DIR")
    run_dir = Path(args.out) / (f"{time.strftime('%Y%m%d-%H%M%S')}-ppo-dagger-{scenario.net}-{scenario.uavs}uav"
                                f"-s{scenario.seed}")
    log = lambda s: print(time.strftime("%H:%M:%S"), s, file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    make_folder(run_dir)
    try:
        out = run_dir / "policy.npz"
        res = {"kept_round": -1}
        if args.rounds:
            res = dagger.train(scenario, start, args.rounds, args.round_slots, run_dir / "cache", out, args.hidden,
                               epochs=args.bc_epochs, first_epochs=args.bc_epochs, moves=args.expert_search_moves,
                               seed=scenario.seed, val_slots=args.val_slots, arch=args.student,
                               slots_from=args.slots_from, log=log)
            (run_dir / "policy-history.json").rename(run_dir / "history.json")
        kept = files.load(out) if out.is_file() else start
        dagger_s = time.perf_counter() - t0
        val = dagger.held_out(scenario, args.slots_from, scenario.seed, args.val_slots)[0]
        test = test_slots(scenario, args.test_slots, scenario.seed)
        curve_slots, points = test[:args.curve_slots], []
        before_ppo = kept
        if args.steps:
            chunks = run_dir / "chunks"
            chunks.mkdir()
            kept = finetune(scenario, kept, args.steps, val, slots=args.slots_from, chunk=min(args.steps, args.ppo_chunk),
                            seed=scenario.seed, log=log, curve_slots=curve_slots, curve=points,
                            learning_rate=args.ppo_lr, temperature=args.ppo_temperature,
                            save_each=lambda p, k: (files.save(p, chunks / f"ppo-{k}.npz"),
                                                    (run_dir / "curve-points.json").write_text(json.dumps(points))))
        comparison = paired(before_ppo, kept, test)
        # a start already trained by PPO has its own imitation start: PPO's gain is counted from there
        root = None if args.rounds else before_ppo.meta.get("ppo_start")
        if kept.meta.get("ppo_steps"):  # what PPO started from, and what it gained on slots nobody chose by
            kept.meta.update({"ppo_start": root or (path.name if not args.rounds else "the DAgger rounds' policy"),
                              "paired_vs_start": paired(files.load(files.bundled_or(root)), kept, test) if root
                              else comparison, "command": command_line()})
        files.save(kept, out)
        (run_dir / "args.json").write_text(json.dumps({k: v for k, v in vars(args).items() if not k.startswith("_")},
                                                      indent=2, default=str))
        result = {"run_dir": str(run_dir), "train_s": time.perf_counter() - t0, "dagger_s": dagger_s,
                  "kept_round": res["kept_round"], "ppo_steps": kept.meta.get("ppo_steps", 0),
                  "trained_by": files.trained_by(kept.meta), "paired_start_vs_kept": comparison,
                  "val_slots": args.val_slots, "val_mean_total_s": mean_total(kept, val),
                  "respect": respect(kept, scenario, args.eval_episodes)}
        (run_dir / "eval.json").write_text(json.dumps(result, indent=2))
        if points:
            learning_curve.write(run_dir, points, learning_curve.references(scenario, curve_slots, cache=args.curve_cache),
                                 f"PPO from {path.name} on {scenario.net}, {scenario.uavs} UAVs: {args.steps:,} steps, "
                                 f"{result['train_s']:.0f} s; {len(curve_slots)} held-out slots",
                                 f"{path.name}: {files.trained_by(before_ppo.meta)}",
                                 scenario.net == "lenet",
                                 {"net": scenario.net, "uavs": scenario.uavs, "ppo_steps": args.steps,
                                  "wall_s": result["train_s"], "seed": scenario.seed, "kept": result["ppo_steps"],
                                  "command": command_line()})
        if args.bundle:
            algo = "ppo" if result["ppo_steps"] else "imitation"  # named for what trained it
            dest = files.POLICY_DIR / files.bundled_name(algo, files.signature(scenario))
            shutil.copy(out, dest)
            result["bundled"] = str(dest)
    except KeyboardInterrupt:
        shutil.rmtree(run_dir, ignore_errors=True)
        print(f"splitinfer train: removed the unfinished run folder {run_dir}", file=sys.stderr)
        raise
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    from splitinfer.core.report import print_table

    r = result["respect"]
    kept_round = "none beat the start policy (kept it)" if res["kept_round"] < 0 else f"round {res['kept_round']}"
    print_table(f"train ppo by DAgger on {scenario.net}, {scenario.uavs} UAVs", ["", "value"], [
        ["run folder", result["run_dir"]],
        ["wall time", f"{result['train_s']:.0f} s ({dagger_s:.0f} s DAgger)"],
        ["DAgger", f"{args.rounds} rounds x {args.round_slots} slots, kept {kept_round}"],
        ["PPO steps after DAgger", f"{result['ppo_steps']:,} kept of {args.steps:,}"],
        ["trained by", result["trained_by"]],
        ["start against kept (paired)", describe(comparison, "start", "kept", scenario.net == "lenet")],
        [f"held-out mean queued total ({args.val_slots} slots)", f"{result['val_mean_total_s']:.6g} s"],
        ["requests respecting constraints", f"{100 * r['respect_requests']:.2f} % of {r['requests']} "
                                            f"({r['episodes']} episodes)"]])
    return 0


def command_line() -> str:
    """The ``splitinfer train ...`` command line being run ("" where not run as ``splitinfer``)."""
    import shlex

    return shlex.join(["splitinfer", *sys.argv[1:]]) if Path(sys.argv[0]).name == "splitinfer" else ""


def respect(policy, scenario, episodes: int, seed: int = 10_000) -> dict:
    """Constraint respect of ``policy``'s served plans (numpy, masked) over fresh random slots."""
    import numpy as np

    from planner.evaluation.episodes import sample_slot
    from planner.evaluation.respect import respect as slot_respect
    from planner.policy.serving import run_policy

    total = None
    for ep in range(episodes):
        state = sample_slot(scenario, np.random.default_rng([seed, ep]))
        r = slot_respect(state, run_policy(policy, state).plan())
        total = r if total is None else total + r
    return {"episodes": episodes, "requests": total.requests, "respect_requests": total.requests_ok / max(total.requests, 1),
            "respect_steps": total.steps_ok / max(total.steps, 1)}


def main(argv=None) -> int:
    """DAgger rounds for one scenario, or (``--refit``) a fresh network fitted to every cached label."""
    from splitinfer.core.extras import MissingExtra, require

    try:
        require("DAgger training", "stable_baselines3", "sb3_contrib", "gymnasium")
    except MissingExtra as exc:
        print(f"train_dagger: error: {exc}", file=sys.stderr)
        return 2
    from splitinfer.cli.options import add_scenario_options, scenario_from_args

    from planner.policy import files
    from planner.policy.serving import resolve
    from planner.solvers.budgets import SEARCH_MOVES
    from planner.training.dagger import VIEWS, refit, train

    p = argparse.ArgumentParser(description="DAgger rounds for one scenario (the scenario options of splitinfer plan)")
    add_scenario_options(p)
    p.add_argument("--start", type=Path, help="policy the first round rolls out (default: the bundled one)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--round-slots", type=int, default=200, help="slots per round")
    p.add_argument("--branches", type=int, default=6)
    p.add_argument("--moves", type=int, default=SEARCH_MOVES)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--first-epochs", type=int, default=40)
    p.add_argument("--student", choices=[*VIEWS, "scorer"], default="mlp")
    p.add_argument("--refit", action="store_true", help="only fit a fresh network to every cached label")
    p.add_argument("--slots-from", choices=["random", "workload"], default="random")
    p.add_argument("--val-slots", type=int, default=60)
    p.add_argument("--prior", type=Path, action="append", default=[], help="cache of an earlier run to start from")
    p.add_argument("--cache", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    scenario = scenario_from_args(a)
    log = lambda s: print(time.strftime("%H:%M:%S"), s, flush=True)  # noqa: E731
    if a.refit:
        print(json.dumps(refit(scenario, [a.cache, *a.prior], a.out, a.student, a.hidden, a.epochs,
                               val_slots=a.val_slots, slots_from=a.slots_from, log=log)))
        return 0
    start = files.load(a.start) if a.start else resolve("imitation", scenario)[1]
    r = train(scenario, start, a.rounds, a.round_slots, a.cache, a.out, a.hidden, a.epochs, a.first_epochs,
              a.branches, a.moves, val_slots=a.val_slots, arch=a.student, slots_from=a.slots_from,
              prior=tuple(a.prior), log=log)
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
