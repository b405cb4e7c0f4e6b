"""Trained policies as small numpy files, and the scenario signature that says where they apply.

A policy file (``.npz``) holds the two-layer tanh MLP (2x64 or 2x128) of the actor (SB3's ``mlp_extractor.policy_net``
and ``action_net``) and a JSON signature of the scenario it was trained for. Serving needs only
numpy: a forward pass is a few microseconds, far below SB3's ``predict``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError

POLICY_DIR = Path(__file__).parent / "policies"
FORMAT = "splitinfer-policy-1"


def signature(s: Scenario) -> dict:
    """What a policy depends on: everything that changes costs, caps or the observation."""
    ch = s.channel
    return {"net": s.net, "uavs": s.uavs, "grid": [s.grid.rows, s.grid.cols, s.grid.cell_m],
            "devices": list(s.devices), "n_hot_cells": len(s.hot_cells) or s.n_hot_cells,
            "slot_s": s.slot_s, "memory_mode": s.memory_mode, "mobility_cells": s.mobility_cells,
            "channel": [ch.bandwidth_hz, ch.tx_power_w, ch.noise_w, ch.h0, ch.interference_activity]}


def mismatch(trained: dict, wanted: dict) -> list[str]:
    return [f"{k} {trained.get(k)!r} (scenario has {wanted[k]!r})" for k in wanted if trained.get(k) != wanted[k]]


@dataclass
class NumpyPolicy:
    layers: list[tuple[np.ndarray, np.ndarray]]  # hidden layers (W, b), tanh
    head: tuple[np.ndarray, np.ndarray]
    signature: dict
    meta: dict

    def logits(self, obs: np.ndarray) -> np.ndarray:
        x = obs
        for w, b in self.layers:
            x = np.tanh(w @ x + b)
        return self.head[0] @ x + self.head[1]

    @property
    def view(self):
        """The observation it was trained on: :class:`~planner.session.SessionView`, or
        :class:`~planner.session.FutureView` where its meta says ``"view": "future"``,
        :class:`~planner.sim_view.SimView` where it says ``"sim"``."""
        from planner.session import FutureView, SessionView

        if self.meta.get("view") == "sim":
            from planner.sim_view import SimView

            return SimView
        return FutureView if self.meta.get("view") == "future" else SessionView

    def act(self, obs: np.ndarray, mask: np.ndarray) -> int:
        z = self.logits(obs)
        z = np.where(mask, z, -np.inf)
        return int(np.argmax(z))


def trained_by(meta: dict) -> str:
    """How a policy file's network was trained, from its meta, as ``plan`` prints it: e.g.
    "DAgger imitation (2 rounds), then 32,768 PPO steps" or "behaviour cloning, no PPO steps".
    (The planner is named ``ppo`` for its MaskablePPO policy; this says what trained the weights.)
    A run started from another policy (the any-swarm trainer's ``start_meta``) counts that one's
    training first: "behaviour cloning, then DAgger imitation (2 runs), no PPO steps"."""
    algo = str(meta.get("algo", "ppo")).upper()
    chain = []
    while meta:
        chain.append(meta)
        meta = meta.get("start_meta")
    hows, steps = [], 0
    for m in reversed(chain):
        trainer, kept = str(m.get("trainer", "")), str(m.get("kept", ""))
        if m.get("imitation_slots") or (m.get("bc_accuracy") is not None and not trainer.startswith("dagger")):
            hows.append("behaviour cloning")
        if trainer.startswith("dagger") or kept.startswith("dagger"):
            hows.append(f"DAgger imitation ({m['rounds']} rounds)" if m.get("rounds") else "DAgger imitation")
        if "ppo_steps" in m:
            steps += int(m["ppo_steps"] or 0)
        elif not (kept == "imitation" or trainer.startswith("dagger")):
            steps += int(m.get("steps") or 0)
    runs = [(h, hows.count(h)) for h in dict.fromkeys(hows)]
    how = ", then ".join(h if n == 1 or "(" in h else f"{h} ({n} runs)" for h, n in runs)
    rl = f"{steps:,} {algo} steps" if steps else f"no {algo} steps"
    return f"{how}, then {rl}" if how and steps else f"{how}, {rl}" if how else rl


def trained_by_file(path: str | Path) -> str:
    """:func:`trained_by` of the policy in ``path`` (either format; a bare name is a bundled file)."""
    from planner import agnostic

    path = Path(path)
    if not path.is_file() and (POLICY_DIR / path.name).is_file():
        path = POLICY_DIR / path.name
    if agnostic.is_agnostic(path):
        return trained_by(agnostic.load(path).header.get("meta", {}))
    return trained_by(load(path).meta)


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


def find_bundled(algo: str, scenario: Scenario) -> Path | None:
    """The bundled policy that serves this scenario (:func:`resolve`), if any."""
    try:
        return resolve(algo, scenario)[0]
    except UserError:
        return None


def _checked(path: Path, scenario: Scenario):
    """The policy in ``path`` (either format: this module's MLP or :mod:`planner.agnostic`'s
    scorer, which a per-scenario file may also hold) and why it does not fit ``scenario``."""
    from planner import agnostic

    if path.is_file() and agnostic.is_agnostic(path):
        loaded = agnostic.load(path)
        return loaded, agnostic.uncovered(loaded.header, scenario)
    loaded = load(path)
    return loaded, mismatch(loaded.signature, signature(scenario))


def resolve(algo: str, scenario: Scenario, policy: str | Path | None = None):
    """The policy ``algo`` serves ``scenario`` with, loaded and checked: the one given, else the
    bundled policy trained for exactly this scenario, else the bundled any-swarm policy of the net
    (:mod:`planner.agnostic`) where its range covers the scenario. ``(path, policy)``, or a
    one-line UserError saying what is missing or differs."""
    from planner import agnostic

    if policy is not None:
        path = Path(policy)
        if path.is_dir():
            path = path / "policy.npz"
        loaded, diff = _checked(path, scenario)
        if diff:
            raise UserError(f"policy {path.name} was trained for another scenario: " + "; ".join(diff))
        return path, loaded
    why = []  # per bundled file: why it does not serve this scenario
    path = POLICY_DIR / bundled_name(algo, signature(scenario))
    if path.is_file():
        loaded, diff = _checked(path, scenario)
        if not diff:
            return path, loaded
        why.append(f"{path.name} was trained for {', '.join(diff)}")
    any_path = agnostic.bundled_path(algo, scenario.net)
    if any_path.is_file():
        loaded = agnostic.load(any_path)
        diff = agnostic.uncovered(loaded.header, scenario)
        if not diff:
            return any_path, loaded
        why.append(f"{any_path.name}: {', '.join(diff)}")
    else:
        why.append(f"no any-swarm {algo} policy {any_path.name} is bundled")
    raise UserError(f"no bundled {algo} policy fits this scenario ({' and '.join(why)}); "
                    f"train one: splitinfer train --net {scenario.net} --uavs {scenario.uavs} "
                    f"--planner {algo}, then pass --policy RUN_DIR")
