"""One policy for any swarm: a shared per-candidate scorer, whatever the UAV or cell count.

Every decision of a :class:`~planner.policy.session.SlotSession` picks one *candidate*: a cell while
the UAVs take their positions, a UAV while layers are placed. The observation is a global
vector (what is being decided) and one feature row per candidate, padded to :data:`MAX_CAND`
rows with absent rows zero; the action is a row index. The network scores each row with the
same small MLP over ``[global, row]`` (so its weights do not depend on how many rows there
are) and the masks keep only allowed rows. Trained once per net over a range of swarms
(:data:`COVER`), it serves 3 to 50 UAVs on grids from 4x4 to 12x12 with 1 to 6 hot cells and any
mix of the known device kinds, without retraining; a scenario outside that range is refused before any work.

Candidate rows (:data:`N_CAND` values):

| while | columns |
|---|---|
| placing layer j (row = UAV, by id) | present, allowed, e_i/560e6, holder, compute left / cap, memory left / budget, j resident, finish of j there, finish of the rest there, queue ahead, transfer from the holder (times in one request's compute on the fastest UAV), finish of j and of the rest minus the best allowed, rank of finish of j among allowed |
| positioning (row = cell) | present, allowed, then columns 14-21: hot, taken, distance to the hot cells' centroid and to the placed UAVs' centroid, distance from this UAV's cell, nearest placed UAV in cells (/10), mean link rate to the placed UAVs / the adjacent-cell rate |

Global (:data:`N_GLOBAL`): positioning, placing, j/L, c_j share, request progress, offset/slot,
requests per UAV, UAVs/20, cells/100 (:data:`UAV_SCALE`, :data:`CELL_SCALE`), the positioned UAV's speed and share of sources, share
placed, slot load (the slot's compute over the swarm's cap).

:data:`FUTURE` (a policy whose header says ``"view": "future"``) adds the requests still to come,
as :func:`planner.policy.views.future_features` sees them from the layer being placed: its 4 globals
after the 13, and one column after the 22 per UAV row (later requests from that UAV arriving
soon). VGG16's expert splits a request over two UAVs when later ones would queue behind it, which
the plain rows do not show; :data:`PLAIN` is the layout of the LeNet and AlexNet policies.
:data:`SIM` adds, per UAV row, :func:`planner.policy.views.sim_features`: the layer's finish there, the
rest's, and the delay to the requests already placed, from ``simulate`` (the cost model's queues,
served in order of readiness, where the plain rows' times book each radio in placement order).
"""
from __future__ import annotations


import numpy as np

from splitinfer.core.config import DEVICE_KINDS, Scenario

from planner.policy.session import REF_MULTS_PER_S, SlotSession
from planner.policy.views import future_features, sim_features

MAX_UAVS = 50
MAX_CELLS = 144
MAX_CAND = max(MAX_UAVS, MAX_CELLS)
#: what the UAV and cell counts are divided by (the first policies' range, 20 UAVs and 10x10 cells:
#: their weights read the same features at any size)
UAV_SCALE = 20
CELL_SCALE = 100
N_GLOBAL = 13
N_CAND = 22

#: the range one policy is trained over and serves
COVER = {"uavs": (3, MAX_UAVS), "rows": (4, 12), "cols": (4, 12), "hot": (1, 6)}


def obs_size() -> int:
    return N_GLOBAL + MAX_CAND * N_CAND


class AnySwarmSession(SlotSession):
    """A :class:`SlotSession` that also keeps, per cell, the distance in cells to the nearest
    placed UAV and the sum of its link rates to the placed UAVs (candidate columns 20 and 21),
    brought up to date as each UAV is placed instead of recomputed over every placed UAV at
    every positioning step (50 steps of a 50-UAV slot)."""

    def __init__(self, state, masked: bool = True, rewarded: bool = True) -> None:
        super().__init__(state, masked=masked, max_uavs=MAX_UAVS, rewarded=rewarded)
        self._dist, self._rate = _cell_tables(state)
        self.nearest_placed = np.full(self.n_cells, np.inf)
        self.rate_sum_placed = np.zeros(self.n_cells)

    def place_cell(self, uav: int, cell: int) -> None:
        super().place_cell(uav, cell)
        np.minimum(self.nearest_placed, self._dist[:, cell], out=self.nearest_placed)
        self.rate_sum_placed += self._rate[:, cell]


def new_session(state, masked: bool = True, rewarded: bool = True) -> AnySwarmSession:  # noqa: D103 (the view interface)
    return AnySwarmSession(state, masked=masked, rewarded=rewarded)


def mask(session: SlotSession) -> np.ndarray:
    return session.mask(MAX_CAND)


def observe(session: SlotSession, m: np.ndarray | None = None) -> np.ndarray:
    """The padded observation: global vector, then MAX_CAND candidate rows (see module docstring)."""
    obs = np.zeros(obs_size(), dtype=np.float32)
    if session.done:
        return obs
    m = mask(session) if m is None else m
    g = obs[:N_GLOBAL]
    rows = obs[N_GLOBAL:].reshape(MAX_CAND, N_CAND)
    s, ids = session, session.ids
    g[6] = len(s.reqs) / len(ids)
    g[7] = len(ids) / UAV_SCALE
    g[8] = s.n_cells / CELL_SCALE
    g[12] = len(s.reqs) * s.profile.total_mults / s.compute_cap_total
    if s.positioning:
        uav = ids[len(s.placed)]
        g[0] = 1.0
        g[9] = s.e[uav] / REF_MULTS_PER_S
        g[10] = s.source_share[uav]
        g[11] = len(s.placed) / len(ids)
        n = s.n_cells
        rows[:n, 0] = 1.0
        rows[:n, 1] = m[:n]
        rows[:n, 14:19] = s.cell_features(m)
        here = s.centers[s.start_cells[uav]]
        rows[:n, 19] = np.hypot(*(s.centers - here).T) / s.diag
        if s.placed:
            rows[:n, 20] = np.minimum(s.nearest_placed, 10.0) / 10.0
            rows[:n, 21] = s.rate_sum_placed / len(s.placed)
        return obs
    s.layer_globals(g)
    n = len(ids)
    f = s.uav_features(m)
    rows[:n, 0] = 1.0
    rows[:n, 1] = m[:n]
    rows[:n, 2] = [s.e[u] / REF_MULTS_PER_S for u in ids]
    rows[:n, 3:11] = f[:, [0, 1, 2, 3, 5, 6, 7, 8]]
    ok = m[:n].astype(bool)
    if ok.any():
        for col, src in ((11, 5), (12, 6)):
            rows[:n, col] = np.minimum(f[:, src] - f[ok, src].min(), 10.0)
        order = np.argsort(np.argsort(np.where(ok, f[:, 5], np.inf), kind="stable"), kind="stable")
        rows[:n, 13] = np.where(ok, order / max(ok.sum(), 1), 1.0)
    return obs


_TABLES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _cell_tables(state) -> tuple[np.ndarray, np.ndarray]:
    """Cell-to-cell distance in cells and link rate over the adjacent-cell rate (cached per grid)."""
    g, ch = state.grid, state.scenario.channel
    key = (g.rows, g.cols, g.cell_m, ch)
    if key not in _TABLES:
        channel = ch.channel()
        n = g.n_cells
        dist = np.array([[g.distance_m(a, b) for b in range(n)] for a in range(n)]) / g.cell_m
        ref = channel.rate_bps(g.cell_m)
        rate = np.array([[channel.rate_bps(max(d, 1.0) * g.cell_m) for d in row] for row in dist]) / ref
        _TABLES[key] = (dist, rate)
    return _TABLES[key]


class View:
    """One observation layout of the shared scorer: ``n_global`` values, then :data:`MAX_CAND`
    rows of ``n_cand``; the interface :func:`planner.policy.serving.run_policy` and the trainers use."""

    def __init__(self, name: str, future: bool, sim: bool = False) -> None:
        self.name, self.future, self.sim = name, future, sim
        self.n_global = N_GLOBAL + (N_FUTURE_GLOBAL if future else 0)
        self.n_cand = N_CAND + (1 if future else 0) + (N_SIM_ROW if sim else 0)

    new_session = staticmethod(new_session)
    mask = staticmethod(mask)

    def obs_size(self) -> int:
        return self.n_global + MAX_CAND * self.n_cand

    def present(self, obs: np.ndarray) -> np.ndarray:
        """How many candidate rows each observation (a batch, one per row) has."""
        return obs[:, self.n_global::self.n_cand].sum(1)

    def observe(self, session: SlotSession, m: np.ndarray | None = None) -> np.ndarray:
        if m is None and not session.done:
            m = mask(session)  # once a step: the plain rows and the sim features both need it
        plain = observe(session, m)
        if not self.future:
            return plain
        obs = np.zeros(self.obs_size(), dtype=np.float32)
        obs[:N_GLOBAL] = plain[:N_GLOBAL]
        rows = obs[self.n_global:].reshape(MAX_CAND, self.n_cand)
        rows[:, :N_CAND] = plain[N_GLOBAL:].reshape(MAX_CAND, N_CAND)
        if not session.done and not session.positioning:
            f = future_features(session, N_FUTURE_GLOBAL + MAX_UAVS)
            obs[N_GLOBAL:self.n_global] = f[:N_FUTURE_GLOBAL]
            n = len(session.ids)
            rows[:n, N_CAND] = f[N_FUTURE_GLOBAL:N_FUTURE_GLOBAL + n]
            if self.sim:
                rows[:n, N_CAND + 1:] = sim_features(session, m, MAX_UAVS).reshape(N_SIM_ROW, MAX_UAVS)[:, :n].T
        return obs


N_FUTURE_GLOBAL = 4
N_SIM_ROW = 3  # sim_features' finish, finish of the rest and delay to the placed requests, per UAV row
PLAIN = View("plain", future=False)
FUTURE = View("future", future=True)
SIM = View("sim", future=True, sim=True)
VIEWS = {v.name: v for v in (PLAIN, FUTURE, SIM)}


def view_of(header: dict) -> View:
    return VIEWS[header.get("view", "plain")]


# -- coverage ----------------------------------------------------------------------------------

def signature(s: Scenario) -> dict:
    """What an any-swarm policy depends on: the net and everything but the swarm's size and mix."""
    ch = s.channel
    return {"net": s.net, "cell_m": s.grid.cell_m, "slot_s": s.slot_s, "memory_mode": s.memory_mode,
            "channel": [ch.bandwidth_hz, ch.tx_power_w, ch.noise_w, ch.h0, ch.interference_activity]}


def uncovered(trained: dict, s: Scenario) -> list[str]:
    """Why a policy trained with signature ``trained`` and range ``cover`` does not fit ``s`` (empty: it fits)."""
    want = signature(s)
    out = [f"{k} {trained['signature'].get(k)!r} (scenario has {want[k]!r})"
           for k in want if trained["signature"].get(k) != want[k]]
    cover = trained["cover"]
    hot = len(s.hot_cells) or s.n_hot_cells
    for name, value in (("uavs", s.uavs), ("rows", s.grid.rows), ("cols", s.grid.cols), ("hot", hot)):
        lo, hi = cover[name]
        if not lo <= value <= hi:
            out.append(f"{name} {value} outside the trained {lo}-{hi}")
    unknown = sorted(set(s.devices) - set(trained["devices"]))
    if unknown:
        out.append(f"device kinds {unknown} not trained on")
    return out


def sample_scenario(base: Scenario, rng: np.random.Generator, min_uavs: int = COVER["uavs"][0]) -> Scenario:
    """A random swarm within :data:`COVER` for ``base``'s net: UAV count (``min_uavs`` up), grid, device
    mix, hot cells, and requests per slot proportional to the swarm (0.3-1.0 per UAV, up to :data:`BUSY_UAVS` UAVs)."""
    import dataclasses

    from splitinfer.core.config import GridConfig

    while True:
        rows = int(rng.integers(COVER["rows"][0], COVER["rows"][1] + 1))
        cols = int(rng.integers(COVER["cols"][0], COVER["cols"][1] + 1))
        if rows * cols - 1 < min_uavs:
            continue
        uavs = int(rng.integers(min_uavs, min(COVER["uavs"][1], rows * cols - 1) + 1))
        if uavs <= rows * cols:
            break
    kinds = list(DEVICE_KINDS)
    mix = tuple(str(k) for k in rng.choice(kinds, size=int(rng.integers(1, len(kinds) + 1)), replace=False))
    hot = int(rng.integers(COVER["hot"][0], min(COVER["hot"][1], uavs) + 1))
    per_uav = float(rng.uniform(0.3, 1.0))
    busy = min(uavs, BUSY_UAVS)
    return dataclasses.replace(base, uavs=uavs, grid=GridConfig(rows, cols, base.grid.cell_m), devices=mix,
                               hot_cells=(), n_hot_cells=hot,
                               requests=max(1, int(round(per_uav * busy * base.slots))))


#: requests a slot are drawn for at most this many UAVs' worth of sources (0.3-1.0 each), so a
#: 50-UAV swarm sees 4-12 a slot, as the default workload's 4 a slot and heavier ones, not 50
BUSY_UAVS = 12
