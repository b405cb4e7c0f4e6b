"""DAgger for the learned planners: the policy drives, the expert says what it should have done.

Plain behaviour cloning (:mod:`planner.training.imitation`) shows the policy only the expert's own
states; one wrong layer early in a slot puts the policy where it never saw a label, and the
errors compound (VGG16: 86 % of the expert's actions copied, its own plans +17.5 % over the
best known). DAgger (Ross, Gordon and Bagnell, AISTATS 2011) trains on the states the policy
itself reaches:

1. roll the current policy out on a random slot (:func:`~planner.evaluation.episodes.sample_slot`);
2. at ``branches`` of its layer decisions, let the expert finish the slot from there: the
   layers already decided stay (``frozen``), the rest is the policy's own completion improved by
   the queue-aware search (:func:`planner.solvers.local_search.improve`, ``moves`` evaluated moves), and every
   step from the branch on is labelled with the expert's choice;
3. add those labels to everything gathered so far, fit the actor again (masked cross-entropy,
   :func:`planner.training.imitation.clone`), and repeat.

Positions: the policy's own cells are its labels (its formation, polished, is within 0.4 % of
the best known on VGG16; the error is in the layers). The policy kept is the round with the
lowest mean queued total on held-out slots (:func:`planner.training.held_out.random_slots`), never
on the seeds ``splitinfer plan`` reports. Each round's labels are written to ``cache_dir`` as
they come, so a stopped run loses at most one chunk.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from splitinfer.core.plan import SlotPlan, in_fifo_order

from planner.evaluation.episodes import sample_slot, workload_slot
from planner.solvers.budgets import SEARCH_MOVES
from planner.solvers.local_search import improve
from planner.solvers.scoring import QueuedScorer
from planner.training.held_out import mean_total, random_slots, workload_slots
from planner.training.imitation import clone, replay, returns_to_go
from planner.training.sb3_weights import from_sb3, scorer_from_sb3

CHUNK = 25  # slots per cache file


def expert_from(state, plan: SlotPlan, decided: int, moves: int = SEARCH_MOVES) -> SlotPlan:
    """``plan`` with its first ``decided`` layer decisions (FIFO order) kept and the rest searched."""
    L = state.profile.n_layers
    frozen = {r.request_id: min(max(decided - i * L, 0), L) for i, r in enumerate(in_fifo_order(state.requests))}
    routes, _ = improve(QueuedScorer(state, plan.positions), plan.routes, moves=moves, frozen=frozen)
    return SlotPlan(plan.positions, routes)


def label_slot(policy, state, rng, branches: int, moves: int, view, formation=None):
    """DAgger labels of one slot, as ``view`` observes it: (obs, mask, action, return-to-go) rows.

    ``formation(state, positions)``: the expert's formation given the policy's; its cells label
    the positioning steps instead of the policy's own (e.g. a hill climb from them)."""
    from planner.policy.serving import run_policy

    plan = run_policy(policy, state).plan()
    n_pos = len(state.uavs)
    n_layers = len(state.requests) * state.profile.n_layers
    picks = [0]
    if n_layers > 1:
        picks += sorted(rng.choice(np.arange(1, n_layers), size=min(branches - 1, n_layers - 1), replace=False).tolist())
    out = []
    for b in picks:
        got = replay(state, expert_from(state, plan, b, moves), view, start=n_pos + b)
        out += [(o, m, a, g) for (o, m, a, _), g in zip(got, returns_to_go([s[3] for s in got]))]
    # the policy's own cells; their return-to-go is the expert's from the first layer on (cells cost nothing)
    g0 = out[0][3] if out else 0.0
    cells = plan if formation is None else SlotPlan(formation(state, plan.positions), plan.routes)
    own = replay(state, cells, view, stop=n_pos)
    out += [(o, m, a, g0 * 0.99 ** (n_pos - k)) for k, (o, m, a, _) in enumerate(own)]
    return out


def label_arrays(rows):
    """(obs, mask, action, return-to-go) rows as the four arrays the cloners fit on."""
    return (np.array([r[0] for r in rows], np.float32), np.array([r[1] for r in rows], bool),
            np.array([r[2] for r in rows], np.int64), np.array([r[3] for r in rows], np.float32))


def collect_round(policy, scenario, n_slots: int, seed: int, round_no: int, cache_dir: Path,
                  branches: int = 6, moves: int = SEARCH_MOVES, view=None, log=print, sample=sample_slot,
                  formation=None):
    """Labels for ``n_slots`` slots (``sample(scenario, rng)``) rolled out by ``policy``, cached in
    chunks under ``cache_dir`` (``formation``: see :func:`label_slot`)."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    parts = []
    for c0 in range(0, n_slots, CHUNK):
        path = cache_dir / f"round{round_no}-{c0:05d}.npz"
        if path.is_file():
            with np.load(path) as z:
                parts.append(tuple(z[k] for k in ("obs", "masks", "acts", "rtg")))
            continue
        rng = np.random.default_rng([seed, 77, round_no, c0])
        t0 = time.perf_counter()
        rows = []
        for _ in range(min(CHUNK, n_slots - c0)):
            rows += label_slot(policy, sample(scenario, rng), rng, branches, moves, view or policy.view,
                               formation)
        data = label_arrays(rows)
        np.savez(path, obs=data[0], masks=data[1], acts=data[2], rtg=data[3])
        parts.append(data)
        log(f"round {round_no}: slots {min(c0 + CHUNK, n_slots)}/{n_slots}, {len(rows)} labels, {time.perf_counter() - t0:.0f} s")
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(4))


def load_labels(dirs) -> tuple | None:
    """Every label cached under ``dirs`` (chunk files of :func:`collect_round`), or None."""
    parts = []
    for d in dirs:
        for path in sorted(Path(d).glob("round*.npz")):
            with np.load(path) as z:
                parts.append(tuple(z[k] for k in ("obs", "masks", "acts", "rtg")))
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(4)) if parts else None


def held_out(scenario, slots_from: str, seed: int, n: int):
    """(held-out slots, the training sampler) for ``slots_from`` (see :func:`train`)."""
    if slots_from == "random":
        return random_slots(scenario, n, seed), sample_slot
    return workload_slots(scenario, n, seed), lambda s, g: workload_slot(s, g)


#: the observation each MLP student is fitted on (:class:`planner.training.layer_env.LayerEnv`'s ``view``)
VIEWS = {"mlp": "plain", "mlp-future": "future", "mlp-sim": "sim"}


class Student:
    """The network DAgger fits: ``"mlp"`` (the 5-UAV policies' 2-layer MLP over
    :class:`~planner.policy.views.PlainView`; ``"mlp-future"``/``"mlp-sim"`` over
    :class:`~planner.policy.views.FutureView`/:class:`~planner.policy.views.SimView`) or ``"scorer"``
    (the shared per-candidate scorer of :mod:`planner.policy.any_swarm`, here trained on one scenario
    and saved as covering only it)."""

    def __init__(self, arch: str, scenario, hidden: int, seed: int) -> None:
        from stable_baselines3.common.vec_env import DummyVecEnv

        self.arch, self.scenario = arch, scenario
        if arch in ("mlp", "mlp-future", "mlp-sim"):
            from planner.training.layer_env import LayerEnv
            from planner.training.rl import TrainConfig, make_model

            cfg = TrainConfig(scenario=scenario, hidden=hidden, seed=seed, n_envs=1)
            env = LayerEnv(scenario, view=VIEWS[arch])  # its spaces only: fitted here, not stepped
            self.model = make_model(cfg, DummyVecEnv([lambda: env]))
            self.view = env.view
        elif arch == "scorer":
            from sb3_contrib import MaskablePPO

            from planner.policy import any_swarm
            from planner.training.any_swarm_model import AnySwarmEnv, scorer_policy_class

            self.model = MaskablePPO(scorer_policy_class(), DummyVecEnv([lambda: AnySwarmEnv(scenario)]), n_steps=128,
                                     batch_size=128, seed=seed, policy_kwargs={"ortho_init": False}, device="cpu")
            self.view = any_swarm
        else:
            raise ValueError(f"unknown student {arch!r}")

    def groups(self, obs):
        if self.arch != "scorer":
            return None
        from planner.policy import any_swarm

        return np.ceil(obs[:, any_swarm.N_GLOBAL::any_swarm.N_CAND].sum(1) / 10)  # like-sized batches

    def policy(self, meta: dict):
        from planner.policy import files

        if self.arch != "scorer":
            meta = {**meta, **({"view": VIEWS[self.arch]} if VIEWS[self.arch] != "plain" else {})}
            return from_sb3(self.model, files.signature(self.scenario), meta)
        from planner.policy import any_swarm

        s = self.scenario
        hot = len(s.hot_cells) or s.n_hot_cells
        cover = {"uavs": [s.uavs, s.uavs], "rows": [s.grid.rows] * 2, "cols": [s.grid.cols] * 2, "hot": [hot, hot]}
        return scorer_from_sb3(self.model, {"signature": any_swarm.signature(s), "cover": cover,
                                     "devices": sorted(set(s.devices)), "algo": "ppo", "meta": meta})

    def save(self, policy, path: Path) -> None:
        from planner.policy import files

        if self.arch != "scorer":
            files.save(policy, path)
        else:
            files.save_any_swarm(policy, path)


def train(scenario, start_policy, rounds: int, slots_per_round: int, cache_dir: Path, out: Path,
          hidden: int = 128, epochs: int = 20, first_epochs: int = 40, branches: int = 6,
          moves: int = SEARCH_MOVES, seed: int = 0, val_slots: int = 60, arch: str = "mlp", slots_from: str = "random",
          prior: tuple[Path, ...] = (), log=print) -> dict:
    """``rounds`` of DAgger from ``start_policy``; writes the best round's policy to ``out``.

    ``slots_from``: ``"random"`` slots (:func:`~planner.evaluation.episodes.sample_slot`, held-out slots
    :func:`planner.training.held_out.random_slots`) or ``"workload"`` slots as ``splitinfer plan``
    plays them (:func:`~planner.evaluation.episodes.workload_slot`: training seeds from 10,000 up, held-out
    seeds 5000-5000+val_slots; the tables report 0-9, the tests 1000-2001). ``prior``: caches of
    earlier runs whose labels start the aggregate."""
    import torch

    torch.set_num_threads(1)
    student = Student(arch, scenario, hidden, seed)
    val, sample = held_out(scenario, slots_from, seed, val_slots)
    t0 = time.perf_counter()
    best = (mean_total(start_policy, val), start_policy, -1)
    log(f"start policy: held-out mean total {best[0]:.6g} s")
    policy, data, history = start_policy, load_labels(prior), []
    for k in range(rounds):
        new = collect_round(policy, scenario, slots_per_round, seed, k, cache_dir, branches, moves, student.view, log,
                            sample)
        data = new if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, new))
        acc = clone(student.model, data, epochs=first_epochs if k == 0 else epochs, seed=seed + k,
                    groups=student.groups(data[0]))
        meta = {"algo": "ppo", "trainer": "dagger", "student": arch, "rounds": k + 1, "slots_from": slots_from,
                "slots_per_round": slots_per_round, "branches": branches, "expert_moves": moves,
                "hidden": None if arch == "scorer" else hidden, "labels": int(len(data[2])), "bc_accuracy": acc,
                "seed": seed, "train_s": time.perf_counter() - t0}
        policy = student.policy(meta)
        score = mean_total(policy, val)
        history.append({"round": k, "labels": int(len(data[2])), "accuracy": acc, "val_mean_total_s": score,
                        "elapsed_s": time.perf_counter() - t0})
        student.save(policy, out.parent / f"{out.stem}-round{k}.npz")
        log(f"round {k}: {len(data[2])} labels, {100 * acc:.1f} % copied, held-out mean total {score:.6g} s "
            f"(best {best[0]:.6g}), {time.perf_counter() - t0:.0f} s")
        if score < best[0]:
            best = (score, policy, k)
    score, chosen, k = best
    if k >= 0:
        meta = chosen.header["meta"] if arch == "scorer" else chosen.meta
        meta.update({"kept_round": k, "val_slots": val_slots, "val_mean_total_s": score})
        student.save(chosen, out)
    (out.parent / (out.stem + "-history.json")).write_text(json.dumps(history, indent=1))
    return {"kept_round": k, "history": history}


def refit(scenario, cache_dirs, out: Path, arch: str = "mlp-future", hidden: int = 256, epochs: int = 40,
          seed: int = 0, val_slots: int = 60, slots_from: str = "random", log=print) -> dict:
    """A fresh network fitted to every label a DAgger run cached (all rounds at once), written
    beside ``out`` as ``<stem>-refit.npz`` with its held-out score, to set against the run's rounds."""
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    data = load_labels(cache_dirs)
    student = Student(arch, scenario, hidden, seed)
    acc = clone(student.model, data, epochs=epochs, seed=seed)
    meta = {"algo": "ppo", "trainer": "dagger-refit", "student": arch, "hidden": hidden, "labels": int(len(data[2])),
            "bc_accuracy": acc, "epochs": epochs, "seed": seed,
            "refit_s": time.perf_counter() - t0}
    policy = student.policy(meta)
    score = mean_total(policy, held_out(scenario, slots_from, seed, val_slots)[0])
    meta["val_mean_total_s"] = score
    student.save(policy, out.parent / f"{out.stem}-refit.npz")
    log(f"refit: {len(data[2])} labels, {100 * acc:.1f} % copied, held-out mean total {score:.6g} s, "
        f"{time.perf_counter() - t0:.0f} s")
    return meta
