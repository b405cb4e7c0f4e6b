"""What a planner sees (:class:`SwarmState`) and returns (:class:`SlotPlan`), and the one
function that scores a plan against the cost model (:func:`evaluate`).

Planners, the gym environment, the runtime's predictions and the reports all score plans here,
so every one of them optimises the latency the runtime is predicted to produce.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping, Sequence

from splitinfer.core.caps import held_weight_bytes, within_cap
from splitinfer.core.channel import Grid, cell_pair_rate, rate_table_bps
from splitinfer.core.config import DeviceKind, Scenario
from splitinfer.core.costs import NetProfile
from splitinfer.core.latency import Timed, compute_s, isolated_s, shared_bytes, simulate


@dataclass(frozen=True)
class Request:
    """One inference request: captured by UAV ``source`` at ``offset_s`` into slot ``slot``."""

    request_id: int
    source: int
    slot: int
    offset_s: float
    image: int  # index into the run's image set

    @property
    def fifo_key(self) -> tuple[float, int]:
        """Where the request stands in the swarm's FIFO queues: by arrival, ties by id."""
        return (self.offset_s, self.request_id)


def in_fifo_order(requests: Sequence[Request]) -> list[Request]:
    """The requests in the order the FIFO queues serve them (:attr:`Request.fifo_key`)."""
    return sorted(requests, key=lambda r: r.fifo_key)


@dataclass(frozen=True)
class UavState:
    uav_id: int
    kind: DeviceKind
    cell: int  # position at the start of the slot (before this slot's move)


@dataclass(frozen=True)
class SwarmState:
    """Everything a planner may use for one slot: roster, resources, positions, hot cells, requests."""

    scenario: Scenario
    profile: NetProfile
    slot: int
    uavs: tuple[UavState, ...]
    hot_cells: tuple[int, ...]
    requests: tuple[Request, ...]

    # the planners ask for these thousands of times a slot: worked out once (the state is frozen)
    @cached_property
    def grid(self) -> Grid:
        return self.scenario.grid.grid()

    @cached_property
    def uav_ids(self) -> tuple[int, ...]:
        return tuple(u.uav_id for u in self.uavs)

    @cached_property
    def _kinds(self) -> dict[int, DeviceKind]:
        return {u.uav_id: u.kind for u in self.uavs}

    def kind(self, uav_id: int) -> DeviceKind:
        return self._kinds[uav_id]

    def mults_per_s(self) -> dict[int, float]:
        return {u.uav_id: u.kind.mults_per_s for u in self.uavs}

    def compute_cap(self, uav_id: int) -> float:
        """c_bar_i: multiplications UAV i may take on in one slot (eq. 8b)."""
        return self.kind(uav_id).mults_per_s * self.scenario.slot_s

    def positions(self) -> dict[int, int]:
        return {u.uav_id: u.cell for u in self.uavs}

    def latency_scale(self) -> float:
        """One request's whole compute on the fastest UAV: the unit learned planners see latency in."""
        return compute_s(self.profile.total_mults, max(self.mults_per_s().values()))


@dataclass
class SlotPlan:
    """A planner's answer: where each UAV is during the slot, and the UAV for each layer of each request."""

    positions: dict[int, int]
    routes: dict[int, tuple[int, ...]]
    planner: str = ""
    decision_s: float = 0.0
    info: dict = field(default_factory=dict)  # planner-specific facts (bound, gap, ...)


class Violation(str):
    """One broken constraint: its message, and its ``kind`` for code to branch on.

    Kinds: ``positions`` (not one cell per roster UAV), ``grid``, ``shared_cell`` (8g),
    ``hot_cells`` (8h), ``mobility``, ``route`` (8c), ``memory`` (8a), ``compute`` (8b).
    A ``str`` so messages print and compare as before.
    """

    kind: str

    def __new__(cls, kind: str, message: str) -> "Violation":
        v = super().__new__(cls, message)
        v.kind = kind
        return v


#: Violations that leave no routes to score.
UNSCORABLE = frozenset({"positions", "route"})


@dataclass(frozen=True)
class RequestCost:
    request_id: int
    isolated_s: float  # alone on an idle swarm (the paper's latency)
    predicted_s: float  # with FIFO queueing behind this slot's other requests
    shared_bytes: int


@dataclass
class PlanCost:
    requests: dict[int, RequestCost]
    violations: list[Violation]

    @property
    def feasible(self) -> bool:
        return not self.violations

    @property
    def mean_s(self) -> float:
        return sum(r.predicted_s for r in self.requests.values()) / max(len(self.requests), 1)

    @property
    def total_shared_bytes(self) -> int:
        return sum(r.shared_bytes for r in self.requests.values())


def rate_fn(state: SwarmState, positions: Mapping[int, int]):
    """``rate(i, k)``: rho_ik between UAVs i != k at ``positions`` (as they are now: a copy is kept).
    Without interference a pair's rate is its two cells' and is looked up when asked, so a
    50-UAV slot that uses a few links does not build all 2,450."""
    channel = state.scenario.channel.channel()
    if channel.interference_activity > 0.0:
        table = rate_table_bps(channel, state.grid, positions)
        return lambda i, k: table[(i, k)]
    cell, pair = dict(positions), cell_pair_rate(channel, state.grid)

    def rate(i: int, k: int) -> float:
        if i == k:
            raise KeyError((i, k))  # as the table: a UAV has no link to itself
        return pair(cell[i], cell[k])
    return rate


def layers_held(uav_ids: Sequence[int], routes: Mapping[int, Sequence[int]]) -> dict[int, list[int]]:
    """The paper layers each UAV runs for these routes, one entry per request (j 1-based)."""
    out: dict[int, list[int]] = {u: [] for u in uav_ids}
    for route in routes.values():
        for j, uav in enumerate(route, start=1):
            out[uav].append(j)
    return out


def memory_use(state: SwarmState, routes: Mapping[int, Sequence[int]]) -> dict[int, int]:
    """Weight bytes each UAV must hold for these routes, under the scenario's memory reading."""
    m = state.profile.weight_bytes_by_layer()
    return {u: held_weight_bytes(m, layers, state.scenario.memory_mode)
            for u, layers in layers_held(state.uav_ids, routes).items()}


def compute_use(state: SwarmState, routes: Mapping[int, Sequence[int]]) -> dict[int, float]:
    use = {u: 0.0 for u in state.uav_ids}
    for route in routes.values():
        for j, uav in enumerate(route, start=1):
            use[uav] += state.profile.layers[j - 1].mults
    return use


def violations(state: SwarmState, plan: SlotPlan) -> list[Violation]:
    """Every constraint of eqs. 8a-8h (plus the mobility limit) that ``plan`` breaks."""
    out: list[Violation] = []
    ids = set(state.uav_ids)
    grid = state.grid
    pos = plan.positions
    if set(pos) != ids:
        out.append(Violation("positions", f"positions given for {sorted(pos)}, roster is {sorted(ids)}"))
        return out
    if any(not grid.contains(c) for c in pos.values()):
        out.append(Violation("grid", "a UAV is placed outside the grid"))
    if len(set(pos.values())) != len(pos):
        out.append(Violation("shared_cell", "two UAVs share a cell (8g)"))
    missing_hot = [h for h in state.hot_cells if h not in set(pos.values())]
    if missing_hot:
        out.append(Violation("hot_cells", f"hot cells {missing_hot} not covered (8h)"))
    limit = state.scenario.mobility_cells
    if limit:
        for u in state.uavs:
            if grid.moves(u.cell, pos[u.uav_id]) > limit:
                out.append(Violation("mobility", f"UAV {u.uav_id} moves more than {limit} cells"))
    bad_routes = False
    for req in state.requests:
        route = plan.routes.get(req.request_id)
        if route is None:
            out.append(Violation("route", f"request {req.request_id} has no route (8c)"))
            bad_routes = True
        elif len(route) != state.profile.n_layers or any(u not in ids for u in route):
            out.append(Violation("route", f"request {req.request_id}: route {route} is not one roster UAV per layer (8c)"))
            bad_routes = True
    if bad_routes:  # resources cannot be counted on routes that do not exist
        return out
    for uav, used in memory_use(state, plan.routes).items():
        if used > state.kind(uav).memory_bytes:
            out.append(Violation("memory", f"UAV {uav} needs {used} weight bytes, budget {state.kind(uav).memory_bytes} (8a)"))
    for uav, used in compute_use(state, plan.routes).items():
        if not within_cap(used, state.compute_cap(uav)):
            out.append(Violation("compute", f"UAV {uav} takes {used:.0f} mults, cap {state.compute_cap(uav):.0f} per slot (8b)"))
    return out


def evaluate(state: SwarmState, plan: SlotPlan) -> PlanCost:
    """Constraint violations and, per request, isolated and queued latency and shared bytes."""
    bad = violations(state, plan)
    if any(v.kind in UNSCORABLE for v in bad):
        return PlanCost({}, bad)
    rates = rate_fn(state, plan.positions)
    e = state.mults_per_s()
    timed = [Timed(r.request_id, r.source, r.offset_s, tuple(plan.routes[r.request_id]))
             for r in in_fifo_order(state.requests)]
    finish = simulate(state.profile, timed, e, rates)
    costs = {
        t.request_id: RequestCost(t.request_id, isolated_s(state.profile, t.source, t.route, e, rates),
                                  finish[t.request_id] - t.arrival_s,
                                  shared_bytes(state.profile, t.source, t.route))
        for t in timed
    }
    return PlanCost(costs, bad)
