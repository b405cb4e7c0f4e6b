"""The served policies as numpy networks: a forward pass, then the argmax over the allowed actions.

- :class:`NumpyPolicy`: the per-scenario actor, a two-layer tanh MLP (2x64 or 2x128; SB3's
  ``mlp_extractor.policy_net`` and ``action_net``) over a fixed-size view (:mod:`planner.policy.views`).
- :class:`AnySwarmPolicy`: the any-swarm scorer (:mod:`planner.policy.any_swarm`), one MLP that
  gives each candidate row its logit, whatever the number of rows.

Serving needs only numpy: a forward pass is a few microseconds, far below SB3's ``predict``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.policy.any_swarm import MAX_CAND, View, view_of
from planner.policy.views import VIEWS, PlainView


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
        """The view it was trained on, as its meta's ``"view"`` names it (:class:`PlainView` without one)."""
        return VIEWS.get(self.meta.get("view"), PlainView)

    def act(self, obs: np.ndarray, mask: np.ndarray) -> int:
        z = self.logits(obs)
        z = np.where(mask, z, -np.inf)
        return int(np.argmax(z))


@dataclass
class AnySwarmPolicy:
    """The per-candidate scorer as numpy: tanh hidden layers, then one logit per candidate row."""

    layers: list[tuple[np.ndarray, np.ndarray]]  # (W, b), the last one maps to a single logit
    header: dict

    def __post_init__(self) -> None:
        # served in float32, like the observation and like training (torch): a mixed product would
        # skip BLAS, and float64's tanh costs about four times float32's
        self._f32 = [(np.ascontiguousarray(w.T, dtype=np.float32), b.astype(np.float32)) for w, b in self.layers]
        # the first layer split into its global and its candidate-row part: the global part is
        # one vector product a decision, not one a row, and the rows need no concatenation
        w0, b0 = self._f32[0]
        n_global = self.view.n_global
        self._w0_global, self._b0 = w0[:n_global], b0
        self._w0_row = np.ascontiguousarray(w0[n_global:])

    @property
    def view(self) -> View:
        return view_of(self.header)

    @property
    def signature(self) -> dict:
        return self.header["signature"]

    def logits_of(self, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The logits of candidate rows ``rows`` alone: each row is scored on its own, so scoring
        only the allowed ones gives them the same numbers for less work (few where the mobility
        limit or the hot cells still to cover leave few cells, or the caps few UAVs)."""
        v = self.view
        x = obs[v.n_global:].reshape(MAX_CAND, v.n_cand)[rows] @ self._w0_row
        x += obs[:v.n_global] @ self._w0_global + self._b0
        np.tanh(x, out=x)
        for w, b in self._f32[1:-1]:
            x = x @ w
            x += b
            np.tanh(x, out=x)
        w, b = self._f32[-1]
        return x @ w[:, 0] + b[0]

    def logits(self, obs: np.ndarray, n_rows: int) -> np.ndarray:
        return self.logits_of(obs, np.arange(n_rows))

    def act(self, obs: np.ndarray, m: np.ndarray) -> int:
        rows = np.flatnonzero(m)
        return int(rows[np.argmax(self.logits_of(obs, rows))])
