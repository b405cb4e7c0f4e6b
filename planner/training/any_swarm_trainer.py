"""Training the any-swarm policy (:mod:`planner.policy.any_swarm`): imitation of the search expert, then
MaskablePPO and DAgger.

:func:`train` warm-starts the scorer (:mod:`planner.training.any_swarm_model`) by behaviour cloning
of the expert (:mod:`planner.training.imitation`) on freshly drawn swarms, then optionally runs
PPO and rounds of DAgger (:func:`planner.training.dagger.collect_round` over freshly drawn swarms:
the policy plans, the expert finishes the slot from its branch points, the labels join the
aggregate and the scorer is refitted), keeping whichever checkpoint plans best on held-out swarms
(:func:`planner.training.held_out.mean_ratio` to greedy+search on
:func:`~planner.training.held_out.random_swarm_slots`, slots drawn from their own seed, never a
table's), and writes the numpy policy. PPO (on swarms of ``ppo_min_uavs`` UAVs or more, its critic
first fitted to the start's own returns) is kept only where it lowered the queued total against
its start on other held-out swarms, paired per slot, the 95 % interval below zero
(:func:`~planner.training.held_out.paired_change`). The policy's meta records the range, the
command, the labels and every checkpoint tried.
"""
from __future__ import annotations

import functools
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splitinfer.core.config import DEVICE_KINDS, Scenario
from splitinfer.core.errors import UserError

from planner.evaluation.episodes import sample_slot
from planner.policy import any_swarm
from planner.policy.files import any_swarm_path, load_any_swarm, save_any_swarm
from planner.training.any_swarm_model import HIDDEN, AnySwarmEnv, scorer_policy_class
from planner.training.held_out import mean_ratio, paired_change, random_swarm_slots
from planner.training.sb3_weights import load_scorer, scorer_from_sb3


@dataclass
class AnySwarmConfig:
    base: Scenario
    imitation_slots: int = 400
    expert_moves: int = 2000
    bc_epochs: int = 30
    steps: int = 0  # PPO steps after imitation
    learning_rate: float = 1e-4
    n_envs: int = 4
    seed: int = 0
    val_slots: int = 40
    expert_cache: Path | None = None  # keep the expert's steps here (and reuse them when present)
    dagger_rounds: int = 0  # DAgger rounds after imitation/PPO (the policy drives, the expert finishes)
    dagger_slots: int = 100  # random swarms' slots per round
    dagger_branches: int = 6
    dagger_moves: int = 2000
    dagger_epochs: int = 15
    dagger_cache: Path | None = None  # each round's labels, in chunks (a stopped run resumes from them)
    start: Path | None = None  # an any-swarm policy file to go on from instead of imitation
    dagger_formation_rounds: int = 0  # >0: positioning labelled by a hill climb from the policy's formation
    dagger_formation_max_uavs: int = 8  # climb only in swarms this small (a round costs seconds at 14-20 UAVs)
    dagger_prior: tuple[Path, ...] = ()  # DAgger caches of earlier runs, added to the aggregate first
    #: DAgger's swarms: this many UAVs or more; a tuple gives each round its own (the last repeats),
    #: a curriculum over swarm sizes (e.g. large swarms first, where the start is weakest, then all)
    dagger_min_uavs: int | tuple[int, ...] = any_swarm.COVER["uavs"][0]
    view: str = "plain"  # the observation (any_swarm.VIEWS); "future" adds the requests still to come
    hidden: int = HIDDEN  # the scorer's width (two tanh layers)
    command: str = ""  # how the run was started, kept in the policy's meta
    ppo_min_uavs: int = any_swarm.COVER["uavs"][0]  # PPO's swarms: this many UAVs or more
    warmup_slots: int = 0  # before PPO: the critic fitted to the start's returns on this many of its own slots
    paired_slots: int = 100  # held-out swarms (ppo_min_uavs up) on which PPO must beat its start, paired


def train(cfg: AnySwarmConfig, out: Path, log=print) -> dict:
    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from planner.planners.greedy import GreedySearchPlanner
    from planner.solvers.scoring import QueuedScorer
    from planner.training.imitation import clone, collect
    from planner.training.sb3_logging import log_nowhere

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    start = load_any_swarm(cfg.start) if cfg.start else None
    cover = {k: list(v) for k, v in any_swarm.COVER.items()}
    if start is not None and start.header.get("cover") != cover:
        # the swarms drawn here and the range written into the new file are COVER's: going on from a
        # policy validated on a narrower range would claim the wider one for it
        raise UserError(f"{Path(cfg.start).name} covers {start.header.get('cover')}, and this trainer draws "
                        f"and writes {cover}: train that net's any-swarm policy from imitation instead")
    view = start.view if start else any_swarm.VIEWS[cfg.view]
    hidden = start.layers[0][0].shape[0] if start else cfg.hidden
    venv = DummyVecEnv([lambda: AnySwarmEnv(cfg.base, view, cfg.ppo_min_uavs) for _ in range(cfg.n_envs)])
    venv.seed(cfg.seed)
    model = MaskablePPO(scorer_policy_class(view, hidden), venv, learning_rate=cfg.learning_rate, n_steps=128,
                        batch_size=128, n_epochs=4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0,
                        seed=cfg.seed, policy_kwargs={"ortho_init": False}, device="cpu", verbose=0)
    log_nowhere(model)
    rng_sample = lambda g: sample_slot(any_swarm.sample_scenario(cfg.base, g), g)  # noqa: E731
    cache = cfg.expert_cache
    data = acc = None
    if cache is not None and Path(cache).is_file():
        with np.load(cache) as z:
            data = tuple(z[k] for k in ("obs", "masks", "acts", "rtg"))
    elif cfg.start is None:
        data = collect(cfg.base, cfg.imitation_slots, cfg.seed, sample=rng_sample, view=view,
                       search_moves=cfg.expert_moves, formation_rounds=lambda st: 1 if len(st.uavs) <= 8 else 0,
                       progress=lambda k, n: log(f"expert slot {k}/{n}") if k % 50 == 0 else None)
        if cache is not None:
            np.savez(cache, obs=data[0], masks=data[1], acts=data[2], rtg=data[3])
    if cfg.start is not None:  # go on from a trained policy: its scorer's weights, the cached labels (if any) kept
        load_scorer(model, start)
        log(f"started from {cfg.start}" + (f" and {len(data[2])} cached expert steps" if data else ""))
    else:
        expert_s = time.perf_counter() - t0
        # batches of like-sized observations, so the scorer only runs over rows that exist
        acc = clone(model, data, epochs=cfg.bc_epochs, seed=cfg.seed, groups=np.ceil(view.present(data[0]) / 10))
        bc_s = time.perf_counter() - t0 - expert_s
        log(f"imitation: {len(data[2])} steps, accuracy {acc:.3f}, expert {expert_s:.0f} s, cloning {bc_s:.0f} s")
    slots = random_swarm_slots(cfg.base, cfg.val_slots)
    gs = GreedySearchPlanner(cfg.base)
    reference = []
    for st in slots:
        p = gs.decide(st)
        reference.append(QueuedScorer(st, p.positions).total(p.routes))
    header = {"signature": any_swarm.signature(cfg.base), "cover": any_swarm.COVER,
              "devices": sorted(DEVICE_KINDS), "algo": "ppo", "view": view.name}
    best = scorer_from_sb3(model, header)
    best_score = mean_ratio(best, slots, reference)
    chosen = "imitation" if cfg.start is None else "start"
    log(f"{chosen}: {best_score:.4f} x greedy+search on {len(slots)} held-out slots")
    out.parent.mkdir(parents=True, exist_ok=True)
    labels = [0 if data is None else int(len(data[2]))]  # labels the kept network was fitted on (DAgger adds)
    tried = [{"step": chosen, "val_vs_greedy_search": best_score}]  # every checkpoint scored, kept or not

    priors = prior_runs(cfg.dagger_prior)

    def save(policy, kept, score, n_labels=None):
        if n_labels is not None:
            labels[0] = n_labels
        start = {} if cfg.start is None else {"start": Path(cfg.start).name,
                                             "start_meta": load_any_swarm(cfg.start).header.get("meta")}
        if priors:
            start["prior_runs"] = priors
        policy.header["meta"] = {**start, "imitation_slots": cfg.imitation_slots if data is not None else 0,
                                 "expert_moves": cfg.expert_moves, "bc_accuracy": acc,
                                 "ppo_steps": cfg.steps if kept not in ("imitation", "start") else 0,
                                 "kept": kept, "train_s": time.perf_counter() - t0, "val_vs_greedy_search": score,
                                 "val_slots": len(slots), "seed": cfg.seed, "cover": any_swarm.COVER,
                                 "command": cfg.command, "labels": labels[0], "tried": tried,
                                 **({"dagger_slots": cfg.dagger_slots, "dagger_branches": cfg.dagger_branches,
                                     "dagger_moves": cfg.dagger_moves, "dagger_epochs": cfg.dagger_epochs,
                                     "dagger_formation_rounds": cfg.dagger_formation_rounds,
                                     "dagger_formation_max_uavs": cfg.dagger_formation_max_uavs,
                                     "dagger_min_uavs": cfg.dagger_min_uavs,
                                     "rounds": int(kept.removeprefix("dagger-round")) + 1}
                                    if kept.startswith("dagger") else {})}
        save_any_swarm(policy, out)

    save(best, chosen, best_score)  # usable now, even if PPO is stopped
    if cfg.steps:
        start_policy = best
        if cfg.warmup_slots:
            warm = own_steps(best, cfg, view)
            clone(model, warm, epochs=10, seed=cfg.seed, groups=np.ceil(view.present(warm[0]) / 10))
            log(f"critic warmed up on {len(warm[2])} steps of the start's own plans")
        model.learn(total_timesteps=cfg.steps)
        tuned = scorer_from_sb3(model, {**header})
        score = mean_ratio(tuned, slots, reference)
        paired = paired_change(tuned, start_policy,
                               random_swarm_slots(cfg.base, cfg.paired_slots, seed=4242, min_uavs=cfg.ppo_min_uavs))
        log(f"after {cfg.steps} PPO steps: {score:.4f} x greedy+search; against its start on {paired['slots']} "
            f"held-out swarms of {cfg.ppo_min_uavs}+ UAVs {100 * paired['mean_change']:+.2f} % "
            f"(95 % interval {100 * paired['ci95'][0]:+.2f} to {100 * paired['ci95'][1]:+.2f} %)")
        tried.append({"step": "ppo", "ppo_steps": cfg.steps, "ppo_min_uavs": cfg.ppo_min_uavs,
                      "warmup_slots": cfg.warmup_slots, "val_vs_greedy_search": score, "paired_vs_start": paired})
        if paired["ci95"][1] < 0:  # PPO is kept only where it lowered latency against its start, interval below zero
            best, best_score, chosen = tuned, score, "ppo"
            save(best, chosen, best_score)
    if cfg.dagger_rounds:
        with tempfile.TemporaryDirectory(prefix="any-swarm-dagger-") as scratch:  # labels kept only where asked
            cache = Path(cfg.dagger_cache or scratch)
            best, best_score, chosen = _dagger_rounds(cfg, cache, model, data, best, best_score, chosen, header,
                                                      slots, reference, save, log, tried)
    save(best, chosen, best_score)
    meta = best.header["meta"]
    if cfg.dagger_rounds and cfg.dagger_cache is not None:  # what made these labels, for a run that takes them as prior
        record = {"out": out.name, "train_s": meta["train_s"], "command": cfg.command, "kept": chosen,
                  "labels": meta["labels"], "prior_runs": priors}
        (Path(cfg.dagger_cache) / RUN_RECORD).write_text(json.dumps(record, indent=1))
    log(f"saved {out} ({chosen}), {time.perf_counter() - t0:.0f} s")
    return meta


#: the record a DAgger run leaves in its label cache: its output's name, wall seconds and command
RUN_RECORD = "run.json"


def prior_runs(dirs) -> list[dict]:
    """What made each cache of DAgger labels in ``dirs``: the run record it holds, or only its name
    (wall time unknown) where it holds none. The policy's meta keeps them, so its training history
    counts the runs whose labels it was fitted on but whose weights it did not start from."""
    out = []
    for d in dirs:
        path = Path(d) / RUN_RECORD
        out.append(json.loads(path.read_text()) if path.is_file() else {"cache": Path(d).name, "train_s": None})
    return out


def own_steps(policy, cfg: AnySwarmConfig, view):
    """(obs, mask, action, return-to-go) of ``policy``'s own plans of ``cfg.warmup_slots`` random
    swarms of ``cfg.ppo_min_uavs`` UAVs or more: the returns its critic starts PPO from."""
    from planner.policy.serving import run_policy
    from planner.training.dagger import label_arrays
    from planner.training.imitation import replay, returns_to_go

    rng = np.random.default_rng([cfg.seed, 55])
    rows = []
    for _ in range(cfg.warmup_slots):
        state = sample_slot(any_swarm.sample_scenario(cfg.base, rng, cfg.ppo_min_uavs), rng)
        steps = replay(state, run_policy(policy, state).plan(), view)
        rows += [(o, m, a, g) for (o, m, a, _), g in zip(steps, returns_to_go([s[3] for s in steps]))]
    return label_arrays(rows)


def expert_formation(state, pos, rounds: int = 1, max_uavs: int = 8) -> dict[int, int]:
    """DAgger's positioning label: the best of the policy's formation ``pos``, the current one and
    a compact one, climbed ``rounds`` rounds only in swarms of up to ``max_uavs`` UAVs (8: as the
    imitation expert climbs): a round scores every neighbour formation, seconds at 14-20 UAVs."""
    from planner.solvers.formation_climb import climb_formations
    from planner.solvers.formations import compact_formation

    starts = (dict(pos), state.positions(), compact_formation(state))
    return climb_formations(state, rounds=rounds if len(state.uavs) <= max_uavs else 0, keep=1,
                            starts=starts)[0][1]


def _swarm_slot(base, rng, min_uavs: int):
    """A slot of a random swarm of ``min_uavs`` UAVs or more (DAgger's draw)."""
    return sample_slot(any_swarm.sample_scenario(base, rng, min_uavs), rng)


def _dagger_rounds(cfg: AnySwarmConfig, cache: Path, model, data, best, best_score, chosen, header, slots, reference, save, log,
                   tried: list):
    """``cfg.dagger_rounds`` rounds of :mod:`planner.training.dagger` over random swarms, from ``model``
    (the imitation/PPO network), their labels cached in ``cache``; the best policy so far on the
    held-out ``slots`` is saved as it is found. Returns the (possibly) new ``(best, best_score, chosen)``."""
    from planner.training.dagger import collect_round, load_labels
    from planner.training.imitation import clone

    view = any_swarm.view_of(header)
    prior = load_labels(cfg.dagger_prior) if cfg.dagger_prior else None
    if prior is not None:
        data = prior if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, prior))
        log(f"{len(prior[2])} labels of earlier DAgger runs added")
    policy = scorer_from_sb3(model, {**header})
    schedule = tuple(np.atleast_1d(cfg.dagger_min_uavs).tolist())
    formation = None
    if cfg.dagger_formation_rounds:
        formation = functools.partial(expert_formation, rounds=cfg.dagger_formation_rounds,
                                      max_uavs=cfg.dagger_formation_max_uavs)
    for k in range(cfg.dagger_rounds):
        min_uavs = schedule[min(k, len(schedule) - 1)]
        swarm_slot = functools.partial(_swarm_slot, min_uavs=min_uavs)
        new = collect_round(policy, cfg.base, cfg.dagger_slots, cfg.seed, k, cache, cfg.dagger_branches,
                            cfg.dagger_moves, view=view, log=log, sample=swarm_slot, formation=formation)
        data = new if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, new))
        acc = clone(model, data, epochs=cfg.dagger_epochs, seed=cfg.seed + 1 + k,
                    groups=np.ceil(view.present(data[0]) / 10))
        policy = scorer_from_sb3(model, {**header})
        score = mean_ratio(policy, slots, reference)
        log(f"DAgger round {k} (swarms of {min_uavs}+ UAVs): {len(data[2])} labels, {100 * acc:.1f} % copied, "
            f"{score:.4f} x greedy+search (best {best_score:.4f})")
        tried.append({"step": f"dagger-round{k}", "labels": int(len(data[2])), "val_vs_greedy_search": score})
        if score < best_score:
            best, best_score, chosen = policy, score, f"dagger-round{k}"
            save(best, chosen, best_score, int(len(data[2])))
        else:
            save(best, chosen, best_score)  # the kept policy again, its meta now with this round tried
    return best, best_score, chosen


def _min_uavs(text: str):
    """``--dagger-min-uavs``: one count, or one a round."""
    values = tuple(int(v) for v in text.split(","))
    lo, hi = any_swarm.COVER["uavs"]
    if not all(lo <= v <= hi for v in values):
        raise ValueError(text)
    return values[0] if len(values) == 1 else values


def main(argv=None) -> int:
    """``python -m planner.training.any_swarm_trainer --net NET``: train and write the bundled any-swarm policy."""
    import argparse
    import sys

    from splitinfer.core.config import resolve_scenario

    from planner.evaluation.episodes import EPISODE_WORKLOAD

    p = argparse.ArgumentParser(description=main.__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--net", default="lenet")
    p.add_argument("--imitation-slots", type=int, default=400, help="expert slots for behaviour cloning")
    p.add_argument("--expert-moves", type=int, default=2000, help="the expert's search budget, evaluated moves")
    p.add_argument("--bc-epochs", type=int, default=30)
    p.add_argument("--steps", type=int, default=0, help="MaskablePPO steps after imitation")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="default: planner/policies/ppo-NET-any.npz")
    p.add_argument("--expert-cache", type=Path, default=None, help="keep/reuse the expert's steps in this .npz")
    p.add_argument("--dagger-rounds", type=int, default=0, help="DAgger rounds after imitation (and PPO)")
    p.add_argument("--dagger-slots", type=int, default=100, help="random swarms' slots per DAgger round")
    p.add_argument("--dagger-branches", type=int, default=6, help="expert branch points per slot")
    p.add_argument("--dagger-moves", type=int, default=2000, help="the DAgger expert's search budget, moves")
    p.add_argument("--dagger-epochs", type=int, default=15, help="refit epochs per DAgger round")
    p.add_argument("--dagger-cache", type=Path, default=None, help="DAgger labels per round (resumable)")
    p.add_argument("--val-slots", type=int, default=40, help="held-out random swarms' slots for selection")
    p.add_argument("--dagger-formation-rounds", type=int, default=0,
                   help="label positioning by the best of the policy's, the current and a compact formation, "
                        "climbed this many rounds in small swarms (0: the policy's own cells)")
    p.add_argument("--dagger-formation-max-uavs", type=int, default=8,
                   help="climb the formation only in swarms of up to this many UAVs")
    p.add_argument("--dagger-prior", type=Path, action="append", default=[],
                   help="DAgger cache of an earlier run whose labels join the aggregate (repeatable)")
    p.add_argument("--dagger-min-uavs", type=_min_uavs, default=any_swarm.COVER["uavs"][0],
                   help="DAgger's swarms: this many UAVs up; a comma-separated list gives each round its own "
                        "(the last repeats), e.g. 20,20,3,3: large swarms first, then all")
    p.add_argument("--view", choices=sorted(any_swarm.VIEWS), default="plain",
                   help="observation: plain, or future (adds the requests still to come; VGG16)")
    p.add_argument("--hidden", type=int, default=HIDDEN, help="the scorer's width (two tanh layers)")
    p.add_argument("--start", type=Path, default=None, help="go on from this any-swarm policy (no imitation)")
    p.add_argument("--ppo-min-uavs", type=int, default=any_swarm.COVER["uavs"][0], help="PPO's swarms: this many UAVs up")
    p.add_argument("--warmup-slots", type=int, default=0,
                   help="before PPO, fit the critic to the start's returns on this many of its own slots")
    p.add_argument("--paired-slots", type=int, default=100,
                   help="held-out swarms on which PPO is compared with its start (kept only if faster, paired)")
    a = p.parse_args(argv)
    base = resolve_scenario(overrides={"net": a.net, **EPISODE_WORKLOAD})
    out = a.out or any_swarm_path("ppo" if a.steps else "imitation", a.net)
    cfg = AnySwarmConfig(base, imitation_slots=a.imitation_slots, expert_moves=a.expert_moves,
                         bc_epochs=a.bc_epochs, steps=a.steps, seed=a.seed, expert_cache=a.expert_cache,
                         val_slots=a.val_slots, dagger_rounds=a.dagger_rounds, dagger_slots=a.dagger_slots,
                         dagger_branches=a.dagger_branches, dagger_moves=a.dagger_moves,
                         dagger_epochs=a.dagger_epochs, dagger_cache=a.dagger_cache, start=a.start,
                         dagger_formation_rounds=a.dagger_formation_rounds, dagger_prior=tuple(a.dagger_prior),
                         view=a.view, hidden=a.hidden, dagger_formation_max_uavs=a.dagger_formation_max_uavs,
                         ppo_min_uavs=a.ppo_min_uavs, warmup_slots=a.warmup_slots, paired_slots=a.paired_slots,
                         dagger_min_uavs=a.dagger_min_uavs,
                         command=" ".join(["python -m planner.training.any_swarm_trainer"]  # paths by file name
                                          + [Path(t).name if "/" in t else t for t in (argv or sys.argv[1:])]))
    try:
        train(cfg, out, log=lambda msg: print(time.strftime("%H:%M:%S"), msg, flush=True))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
