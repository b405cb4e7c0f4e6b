"""Policy files (``.npz``): the per-scenario MLP's and the any-swarm scorer's, and what trained them.

A per-scenario file holds the MLP's layers (:class:`~planner.policy.networks.NumpyPolicy`) and a
JSON header with the :func:`signature` of the scenario it was trained for and its training meta;
an any-swarm file holds the scorer's layers (:class:`~planner.policy.networks.AnySwarmPolicy`) and a
header with its signature (:func:`planner.policy.any_swarm.signature`), the range it covers and its
meta. The bundled files lie in :data:`POLICY_DIR`, named by :func:`bundled_name` and :func:`any_swarm_path`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError

from planner.policy.any_swarm import VIEWS as ANY_SWARM_VIEWS
from planner.policy.networks import AnySwarmPolicy, NumpyPolicy

#: the bundled policies (package data)
POLICY_DIR = Path(__file__).parents[1] / "policies"
FORMAT = "splitinfer-policy-1"
ANY_SWARM_FORMAT = "splitinfer-agnostic-policy-1"  # the any-swarm files' format tag, as the bundled files hold it


def signature(s: Scenario) -> dict:
    """What a policy depends on: everything that changes costs, caps or the observation."""
    ch = s.channel
    return {"net": s.net, "uavs": s.uavs, "grid": [s.grid.rows, s.grid.cols, s.grid.cell_m],
            "devices": list(s.devices), "n_hot_cells": len(s.hot_cells) or s.n_hot_cells,
            "slot_s": s.slot_s, "memory_mode": s.memory_mode, "mobility_cells": s.mobility_cells,
            "channel": [ch.bandwidth_hz, ch.tx_power_w, ch.noise_w, ch.h0, ch.interference_activity]}


def mismatch(trained: dict, wanted: dict) -> list[str]:
    return [f"{k} {trained.get(k)!r} (scenario has {wanted[k]!r})" for k in wanted if trained.get(k) != wanted[k]]


def save(policy: NumpyPolicy, path: str | Path) -> Path:
    path = Path(path)
    arrays = {f"w{k}": w for k, (w, _) in enumerate(policy.layers)}
    arrays.update({f"b{k}": b for k, (_, b) in enumerate(policy.layers)})
    header = json.dumps({"format": FORMAT, "signature": policy.signature, "meta": policy.meta,
                         "n_hidden": len(policy.layers)})
    np.savez_compressed(path, head_w=policy.head[0].astype(np.float32), head_b=policy.head[1].astype(np.float32),
                        header=np.array(header), **{k: v.astype(np.float32) for k, v in arrays.items()})
    return path


def load(path: str | Path) -> NumpyPolicy:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"policy file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("format") != FORMAT:
                raise ValueError
            n = header["n_hidden"]
            layers = [(z[f"w{k}"].astype(np.float64), z[f"b{k}"].astype(np.float64)) for k in range(n)]
            head = (z["head_w"].astype(np.float64), z["head_b"].astype(np.float64))
    except (ValueError, KeyError, OSError):
        raise UserError(f"{path} is not a splitinfer policy file") from None
    return NumpyPolicy(layers, head, header["signature"], header["meta"])


def bundled_name(algo: str, sig: dict) -> str:
    return f"{algo}-{sig['net']}-{sig['uavs']}uav.npz"


def any_swarm_path(algo: str, net: str) -> Path:
    """The bundled any-swarm policy of ``algo`` for ``net``."""
    return POLICY_DIR / f"{algo}-{net}-any.npz"


def save_any_swarm(policy: AnySwarmPolicy, path: str | Path) -> Path:
    path = Path(path)
    arrays = {f"w{k}": w.astype(np.float32) for k, (w, _) in enumerate(policy.layers)}
    arrays.update({f"b{k}": b.astype(np.float32) for k, (_, b) in enumerate(policy.layers)})
    header = {**policy.header, "format": ANY_SWARM_FORMAT, "n_layers": len(policy.layers)}
    np.savez_compressed(path, header=np.array(json.dumps(header)), **arrays)
    return path


def load_any_swarm(path: str | Path) -> AnySwarmPolicy:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("format") != ANY_SWARM_FORMAT or header.get("view", "plain") not in ANY_SWARM_VIEWS:
                raise ValueError
            layers = [(z[f"w{k}"].astype(np.float64), z[f"b{k}"].astype(np.float64))
                      for k in range(header["n_layers"])]
    except (ValueError, KeyError, OSError):
        raise UserError(f"{path} is not a splitinfer any-swarm policy file") from None
    return AnySwarmPolicy(layers, header)


def is_any_swarm(path: str | Path) -> bool:
    """Whether ``path`` holds an any-swarm scorer (else it is a per-scenario file, or no policy)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["header"])).get("format") == ANY_SWARM_FORMAT
    except (ValueError, KeyError, OSError):
        return False


#: what a history field holds where the file does not say (a stable-baselines3 zip's imitation)
UNKNOWN = "unknown"


def history(meta: dict) -> dict:
    """What trained a policy file's network, from its meta, as fields: ``algo`` (the RL algorithm its
    steps are counted in: "PPO", "A2C"), ``imitation`` (e.g. "DAgger imitation (2 rounds)", or None
    for none), ``steps`` (that algorithm's steps), ``ppo_steps`` (PPO steps: ``steps`` where the
    algorithm is PPO, else 0) and ``train_s`` (wall seconds of training, None where the meta has none).
    A run started from another policy (the any-swarm trainer's ``start_meta``) counts that one's
    training first: "behaviour cloning, then DAgger imitation (2 runs)"; so do the DAgger runs
    whose labels a run was fitted on (its ``prior_runs``), each once, unless the run started from
    that one's output (then the chain counts it). A prior run of unknown wall time leaves the
    total unknown."""
    algo = str(meta.get("algo", "ppo")).upper()
    chain = []
    while meta:
        chain.append(meta)
        meta = meta.get("start_meta")
    starts = {m.get("start") for m in chain}
    counted: set[str] = set()
    hows, steps, prior_s = [], 0, 0.0
    rounds = []  # of each DAgger run whose weights the chain kept (None: not recorded)
    for m in reversed(chain):
        for run in _prior_runs(m):
            name = run.get("out") or run.get("cache")
            if name in starts or name in counted:
                continue
            counted.add(name)
            hows.append("DAgger imitation")
            prior_s = None if prior_s is None or run.get("train_s") is None else prior_s + float(run["train_s"])
        trainer, kept = str(m.get("trainer", "")), str(m.get("kept", ""))
        if m.get("imitation_slots") or (m.get("bc_accuracy") is not None and not trainer.startswith("dagger")):
            hows.append("behaviour cloning")
        if trainer.startswith("dagger") or kept.startswith("dagger"):
            hows.append("DAgger imitation")
            rounds.append(m.get("rounds"))
        if "ppo_steps" in m:
            steps += int(m["ppo_steps"] or 0)
        elif not (kept == "imitation" or trainer.startswith("dagger")):
            steps += int(m.get("steps") or 0)
    def counted_as(h: str, n: int) -> str:
        if n > 1:
            return f"{h} ({n} runs)"
        if h == "DAgger imitation" and len(rounds) == 1 and rounds[0]:
            return f"{h} ({rounds[0]} round{'s' if rounds[0] != 1 else ''})"
        return h
    how = ", then ".join(counted_as(h, hows.count(h)) for h in dict.fromkeys(hows))
    if algo == "IMITATION":
        algo = "PPO"
    wall = sum(float(m.get("train_s") or 0) + float((m.get("ppo") or {}).get("s") or 0) for m in chain)
    wall = None if prior_s is None else wall + prior_s
    return {"algo": algo, "imitation": how or None, "steps": steps, "ppo_steps": steps if algo == "PPO" else 0,
            "train_s": wall or None}


def _prior_runs(meta: dict):
    """The DAgger runs whose labels ``meta``'s run took as prior, and theirs, depth first."""
    for run in meta.get("prior_runs") or ():
        yield from _prior_runs(run)
        yield run


def describe(h: dict) -> str:
    """A :func:`history` (or :func:`file_history`) in words, as every table naming a learned planner
    prints it: "DAgger imitation (2 rounds), then 32,768 PPO steps; 728 s of training"; what is not
    known (a stable-baselines3 zip's imitation and wall time) is said to be unknown."""
    how, algo, steps = h["imitation"], h["algo"], h["steps"]
    rl = f"{steps:,} {algo} steps" if steps else f"no {algo} steps"
    if how == UNKNOWN:  # a stable-baselines3 zip: its algorithm and steps, nothing else
        return f"stable-baselines3 {algo}, {steps:,} steps; imitation {UNKNOWN}, wall time {UNKNOWN}"
    text = f"{how}, then {rl}" if how and steps else f"{how}, {rl}" if how else rl
    return f"{text}; {h['train_s']:,.0f} s of training" if h["train_s"] else text


def trained_by(meta: dict) -> str:
    """How a policy file's network was trained, from its meta, as ``plan`` prints it: e.g.
    "DAgger imitation (2 rounds), then 32,768 PPO steps" or "behaviour cloning, no PPO steps".
    (The planner is named ``ppo`` for its MaskablePPO policy; this says what trained the weights.)"""
    return describe(history(meta))


def bundled_or(path: str | Path) -> Path:
    """``path``, or the bundled file of that name where ``path`` is a bare name that is not a file here."""
    path = Path(path)
    return POLICY_DIR / path.name if not path.is_file() and (POLICY_DIR / path.name).is_file() else path


def file_history(path: str | Path) -> dict:
    """The training history of the policy in ``path`` (either format, or an SB3 ``model.zip``; a bare
    name is a bundled file): ``file`` (its name), ``path``, ``bundled`` (whether it is one of
    :data:`POLICY_DIR`), the fields of :func:`history` and ``trained_by`` (:func:`describe`). For a
    zip: the SB3 algorithm and its ``num_timesteps``; imitation :data:`UNKNOWN` and ``train_s`` None
    (the zip does not say)."""
    path = bundled_or(path)
    if path.suffix == ".zip":
        from planner.policy.sb3_zip import zip_history

        h = {**zip_history(path), "imitation": UNKNOWN, "train_s": None}
    elif is_any_swarm(path):
        h = history(load_any_swarm(path).header.get("meta", {}))
    else:
        h = history(load(path).meta)
    bundled = path.resolve().parent == POLICY_DIR.resolve()
    return {"file": path.name, "path": str(path), "bundled": bundled, **h, "trained_by": describe(h)}


def trained_by_file(path: str | Path) -> str:
    """:func:`describe` of :func:`file_history`: what trained the policy in ``path``."""
    return file_history(path)["trained_by"]


def served_history(planner) -> dict | None:
    """:func:`file_history` of the policy file a planner serves (a learned planner's ``path``), or
    None for a planner that serves none."""
    path = getattr(planner, "path", None)
    return file_history(path) if path is not None and hasattr(planner, "policy") else None


def served_line(name: str, h: dict) -> str:
    """The line every output that names a learned planner prints under it: which file it serves and
    what trained that file, e.g. "ppo: policy ppo-lenet-5uav.npz, trained by 300,000 PPO steps; 330 s of
    training" (a bundled file by its name, any other by its path)."""
    return f"{name}: policy {h['file'] if h['bundled'] else h['path']}, trained by {h['trained_by']}"
