"""Exact placement for given positions: a flow MILP in HiGHS (paper eq. 8 with caps 8a-8c).

For fixed positions the paper's objective is a sum over requests of isolated latencies: the
capture-to-first transfer (eq. 9), compute c_j / e_i (eq. 10) and each transfer K_j / rho_ik
where consecutive layers sit on different UAVs (eq. 11). The delta*delta products of eq. 8 are
linearised as a unit flow per request through a layered graph: node (j, u) = "layer j on UAV u",
y[r,j,u] its binary use and x[r,j,u,v] the flow on edge (j,u)->(j+1,v), so that
sum_v x[r,j,u,v] = y[r,j,u] and sum_u x[r,j,u,v] = y[r,j+1,v]. Compute caps are one row per UAV;
memory is a row per UAV over z[j,u] >= y[r,j,u] (weights resident once) or over y itself
(``per_request``, eq. 8a literally).

Every request's FIFO-queued latency is at least its isolated latency, so the MILP's dual bound
is also a lower bound on the mean queued latency of *any* plan at these positions; with every
link at the best rate the grid allows (``rate_override``) it bounds every formation.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from splitinfer.core import caps
from splitinfer.core.caps import CAP_TOLERANCE
from splitinfer.core.channel import transfer_s
from splitinfer.core.latency import compute_s
from splitinfer.core.plan import Request, SwarmState, rate_fn

from planner.solvers.budgets import MILP_NODES


@dataclass
class ExactResult:
    routes: dict[int, tuple[int, ...]] | None  # None: no feasible placement found
    objective: float  # sum of isolated latencies of ``routes`` (inf when none)
    bound: float  # proven lower bound on that sum
    status: str  # "optimal", "time_limit" (a node or time limit stopped it), "infeasible"
    seconds: float
    nodes: int = 0

    @property
    def gap(self) -> float:
        if self.routes is None or self.objective <= 0:
            return float("inf") if self.routes is None else 0.0
        return max(0.0, (self.objective - self.bound) / self.objective)


def new_highs():
    """A silent HiGHS instance. Its first construction in a process prints a banner straight to
    file descriptor 1, before any option can be set, which corrupted ``splitinfer plan --json``;
    so fd 1 points at /dev/null while it is built."""
    import os
    import sys

    import highspy

    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    h.setOptionValue("output_flag", False)
    return h

def edge_costs(state: SwarmState, positions: Mapping[int, int],
               rate: Callable[[int, int], float] | None = None):
    """Per-UAV compute seconds per layer and per-pair transfer seconds per layer boundary."""
    rate = rate or rate_fn(state, positions)
    ids = list(state.uav_ids)
    p = state.profile
    comp = np.array([[compute_s(layer.mults, state.kind(u).mults_per_s) for u in ids] for layer in p.layers])
    # tx[j][a][b]: seconds to send the input of layer j+1 (1-based j+1, i.e. in_bytes(j+1)) from a to b
    tx = np.zeros((p.n_layers + 1, len(ids), len(ids)))
    for j in range(1, p.n_layers + 1):
        n = p.in_bytes(j)
        for a, u in enumerate(ids):
            for b, v in enumerate(ids):
                if u != v:
                    tx[j - 1, a, b] = transfer_s(n, rate(u, v))
    return ids, comp, tx


def solve_placement(state: SwarmState, positions: Mapping[int, int], requests: Sequence[Request] | None = None,
                    time_limit_s: float = 10.0, rate: Callable[[int, int], float] | None = None,
                    warm: Mapping[int, Sequence[int]] | None = None,
                    node_limit: int | None = MILP_NODES) -> ExactResult:
    """Minimum total isolated latency over placements that respect 8a-8c at ``positions``.

    ``node_limit`` (branch-and-bound nodes) is the budget that makes a seeded result the same on
    every machine: HiGHS runs single-threaded, so it is deterministic up to the node limit;
    ``time_limit_s`` is only a safety net that a default scenario should never reach.
    """
    import highspy

    t0 = time.perf_counter()
    requests = list(state.requests if requests is None else requests)
    if not requests:
        return ExactResult({}, 0.0, 0.0, "optimal", 0.0)
    ids, comp, tx = edge_costs(state, positions, rate)
    n, L, R = len(ids), state.profile.n_layers, len(requests)
    index = {u: a for a, u in enumerate(ids)}
    per_request = caps.per_request(state.scenario.memory_mode)  # 8a's rows below encode caps.added_weight_bytes

    # column layout: y[r,j,a] | x[r,j,a,b] (j < L-1, a != b counted too; cost 0 on a == b) | z[j,a]
    ny = R * L * n
    nx = R * (L - 1) * n * n
    nz = 0 if per_request else L * n
    ncol = ny + nx + nz

    def y(r, j, a):
        return (r * L + j) * n + a

    def x(r, j, a, b):
        return ny + ((r * (L - 1) + j) * n + a) * n + b

    def z(j, a):
        return ny + nx + j * n + a

    cost = np.zeros(ncol)
    for r, req in enumerate(requests):
        s = index.get(req.source)
        for j in range(L):
            for a in range(n):
                cost[y(r, j, a)] = comp[j, a] + (tx[0, s, a] if (j == 0 and s is not None) else 0.0)
        for j in range(L - 1):
            for a in range(n):
                for b in range(n):
                    cost[x(r, j, a, b)] = tx[j + 1, a, b]

    rows_lo, rows_hi, starts, idx, val = [], [], [], [], []

    def row(lo, hi, cols, coefs):
        rows_lo.append(lo)
        rows_hi.append(hi)
        starts.append(len(idx))
        idx.extend(cols)
        val.extend(coefs)

    for r in range(R):
        row(1.0, 1.0, [y(r, 0, a) for a in range(n)], [1.0] * n)  # 8c for layer 1; flow carries the rest
        for j in range(L - 1):
            for a in range(n):  # out-flow of (j, a) equals its use
                row(0.0, 0.0, [x(r, j, a, b) for b in range(n)] + [y(r, j, a)], [1.0] * n + [-1.0])
            for b in range(n):  # in-flow of (j+1, b) equals its use
                row(0.0, 0.0, [x(r, j, a, b) for a in range(n)] + [y(r, j + 1, b)], [1.0] * n + [-1.0])
    mults = [layer.mults for layer in state.profile.layers]
    wbytes = [layer.weight_bytes for layer in state.profile.layers]
    for a, u in enumerate(ids):
        cols = [y(r, j, a) for r in range(R) for j in range(L)]
        row(-np.inf, state.compute_cap(u) * CAP_TOLERANCE, cols, [float(mults[j]) for r in range(R) for j in range(L)])
        mem = float(state.kind(u).memory_bytes)
        if per_request:
            row(-np.inf, mem, cols, [float(wbytes[j]) for r in range(R) for j in range(L)])
        else:
            row(-np.inf, mem, [z(j, a) for j in range(L)], [float(w) for w in wbytes])
            for r in range(R):
                for j in range(L):
                    row(-np.inf, 0.0, [y(r, j, a), z(j, a)], [1.0, -1.0])

    h = new_highs()
    h.setOptionValue("time_limit", float(time_limit_s))
    h.setOptionValue("threads", 1)
    h.setOptionValue("mip_rel_gap", 1e-6)
    if node_limit is not None:
        h.setOptionValue("mip_max_nodes", int(node_limit))
    lp = highspy.HighsLp()
    lp.num_col_ = ncol
    lp.num_row_ = len(rows_lo)
    lp.col_cost_ = cost
    lp.col_lower_ = np.zeros(ncol)
    lp.col_upper_ = np.ones(ncol)
    lp.row_lower_ = np.array(rows_lo, dtype=float)
    lp.row_upper_ = np.array(rows_hi, dtype=float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = np.array(starts + [len(idx)], dtype=np.int32)
    lp.a_matrix_.index_ = np.array(idx, dtype=np.int32)
    lp.a_matrix_.value_ = np.array(val, dtype=float)
    integ = [highspy.HighsVarType.kContinuous] * ncol
    for k in list(range(ny)) + list(range(ny + nx, ncol)):
        integ[k] = highspy.HighsVarType.kInteger
    lp.integrality_ = integ
    h.passModel(lp)
    if warm is not None:
        sol = np.zeros(ncol)
        for r, req in enumerate(requests):
            route = [index[u] for u in warm[req.request_id]]
            for j, a in enumerate(route):
                sol[y(r, j, a)] = 1.0
                if not per_request:
                    sol[z(j, a)] = 1.0
            for j in range(L - 1):
                sol[x(r, j, route[j], route[j + 1])] = 1.0
        hs = highspy.HighsSolution()
        hs.col_value = list(sol)
        hs.value_valid = True
        h.setSolution(hs)
    h.run()
    status = h.getModelStatus()
    info = h.getInfo()
    seconds = time.perf_counter() - t0
    M = highspy.HighsModelStatus
    has_sol = info.primal_solution_status == 2  # kSolutionStatusFeasible
    if status == M.kInfeasible or not has_sol:
        bound = info.mip_dual_bound if status == M.kTimeLimit else float("inf")
        return ExactResult(None, float("inf"), bound if np.isfinite(bound) else 0.0,
                           "infeasible" if status == M.kInfeasible else "time_limit", seconds)
    col = np.asarray(h.getSolution().col_value)
    routes = {}
    for r, req in enumerate(requests):
        routes[req.request_id] = tuple(ids[int(np.argmax([col[y(r, j, a)] for a in range(n)]))] for j in range(L))
    obj = info.objective_function_value
    bound = info.mip_dual_bound if status != M.kOptimal else min(obj, info.mip_dual_bound)
    return ExactResult(routes, obj, max(0.0, bound), "optimal" if status == M.kOptimal else "time_limit", seconds,
                       int(info.mip_node_count))


def best_rate_bps(state: SwarmState) -> float:
    """The best rate the grid allows (adjacent cells, no interference): above every link's rate."""
    return state.scenario.channel.channel().rate_bps(state.grid.cell_m)


def best_rate_fn(state: SwarmState) -> Callable[[int, int], float]:
    """Every link at :func:`best_rate_bps`: an upper bound on every formation's rates."""
    best = best_rate_bps(state)
    return lambda i, k: best
