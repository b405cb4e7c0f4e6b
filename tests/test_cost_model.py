"""Channel, latency and constraint checks against values worked out by hand."""
import math

import pytest

from splitinfer.core.channel import Channel, Grid, link_rate_bps, rate_table_bps, transfer_s
from splitinfer.core.config import DEVICE_KINDS, DeviceKind, Scenario, resolve_scenario
from splitinfer.core.costs import net_profile
from splitinfer.core.latency import Timed, isolated_s, segments, shared_bytes, simulate
from splitinfer.core.plan import Request, SlotPlan, SwarmState, UavState, evaluate, violations

GRID = Grid(5, 5, 20.0)
DEFAULT = Channel(bandwidth_hz=20e6, tx_power_w=0.1, noise_w=7.9e-9, h0=1e-3)


def test_rate_between_adjacent_cells_by_hand():
    # cells 0 and 1 are 20 m apart: h = 1e-3 / 20^2 = 2.5e-6, P*h = 2.5e-7 W,
    # SNR = 2.5e-7 / 7.9e-9 = 31.6456, rho = 20e6 * log2(32.6456) = 100.576 Mbit/s
    assert GRID.distance_m(0, 1) == 20.0
    assert link_rate_bps(DEFAULT, GRID, 0, 1) == pytest.approx(100.576e6, rel=1e-5)
    # diagonal neighbour: d = 20*sqrt(2), d^2 = 800, SNR = 1.25e-7/7.9e-9 = 15.8228
    assert link_rate_bps(DEFAULT, GRID, 0, 6) == pytest.approx(20e6 * math.log2(1 + 15.8228), rel=1e-5)
    # corner to corner: d^2 = 2*80^2 = 12800 -> about 20 Mbit/s, the DESIGN's lower end
    assert link_rate_bps(DEFAULT, GRID, 0, 24) / 1e6 == pytest.approx(19.84, abs=0.01)


def test_paper_bandwidth_makes_links_slow():
    paper = Channel(1e3, 0.1, 7.9e-9, 1e-3)
    assert link_rate_bps(paper, GRID, 0, 1) == pytest.approx(5028.8, rel=1e-4)  # bits per second
    # an AlexNet input (618,348 bytes) over one 20 m hop takes about 16 minutes
    assert transfer_s(net_profile("alexnet").input_bytes, link_rate_bps(paper, GRID, 0, 1)) / 60 == pytest.approx(16.4, abs=0.1)


def test_interference_term_lowers_the_rate_by_hand():
    sinr = Channel(20e6, 0.1, 7.9e-9, 1e-3, interference_activity=0.5)
    # receiver in cell 1, interferer in cell 2 (20 m from it): I = 0.5 * 2.5e-7 = 1.25e-7 W
    expected = 20e6 * math.log2(1 + 2.5e-7 / (7.9e-9 + 1.25e-7))
    assert link_rate_bps(sinr, GRID, 0, 1, other_cells=[2]) == pytest.approx(expected, rel=1e-9)
    assert link_rate_bps(DEFAULT, GRID, 0, 1, other_cells=[2]) == link_rate_bps(DEFAULT, GRID, 0, 1)
    table = rate_table_bps(sinr, GRID, {0: 0, 1: 1, 7: 2})
    assert table[(0, 1)] == pytest.approx(expected, rel=1e-9)
    assert set(table) == {(0, 1), (1, 0), (0, 7), (7, 0), (1, 7), (7, 1)}


def test_rate_table_is_every_pair_s_own_rate_to_the_bit():
    """50 UAVs on a 12x12 grid, some sharing a cell, asked twice (the second from the rates kept):
    each entry is exactly link_rate_bps of its two cells, with and without interference."""
    import random

    grid = Grid(12, 12, 15.0)
    rng = random.Random(3)
    for channel in (DEFAULT, Channel(20e6, 0.1, 7.9e-9, 1e-3, interference_activity=0.3)):
        for _ in range(2):
            positions = {u: rng.randrange(grid.n_cells) for u in range(50)}
            table = rate_table_bps(channel, grid, positions)
            others = lambda i, k: [c for u, c in positions.items() if u not in (i, k)]  # noqa: E731
            assert len(table) == 50 * 49
            assert all(r == link_rate_bps(channel, grid, positions[i], positions[k], others(i, k))
                       for (i, k), r in table.items())


def test_one_hop_lenet_latency_by_hand():
    """UAV 0 (cell 0) captures, UAV 1 (cell 1, 20 m away, 512e6 mults/s) runs all five layers."""
    profile = net_profile("lenet")
    rate = link_rate_bps(DEFAULT, GRID, 0, 1)
    e = {0: 560e6, 1: 512e6}
    got = isolated_s(profile, 0, (1, 1, 1, 1, 1), e, lambda i, k: rate)
    by_hand = 8 * 12288 / 100.576e6 + 651_720 / 512e6  # 0.9774 ms + 1.2729 ms
    assert got == pytest.approx(by_hand, rel=1e-5)
    assert got == pytest.approx(2.2503e-3, rel=1e-3)
    assert shared_bytes(profile, 0, (1, 1, 1, 1, 1)) == 12288


def test_split_route_latency_by_hand():
    """Capture on 0, conv layers on 0 (no K_0 transfer), fc layers on 1: one hop of K_2 = 1600 bytes."""
    profile = net_profile("lenet")
    rate = link_rate_bps(DEFAULT, GRID, 0, 1)
    e = {0: 560e6, 1: 512e6}
    route = (0, 0, 1, 1, 1)
    assert segments(route) == [(0, (1, 2)), (1, (3, 4, 5))]
    by_hand = (352_800 + 240_000) / 560e6 + 8 * 1600 / rate + (48_000 + 10_080 + 840) / 512e6
    assert isolated_s(profile, 0, route, e, lambda i, k: rate) == pytest.approx(by_hand, rel=1e-12)
    assert shared_bytes(profile, 0, route) == 1600


def test_fifo_queueing_on_a_shared_uav_and_radio():
    profile = net_profile("lenet")
    e = {0: 560e6, 1: 512e6}
    compute0 = profile.total_mults / 560e6
    local = [Timed(1, 0, 0.0, (0,) * 5), Timed(2, 0, 0.0, (0,) * 5)]
    done = simulate(profile, local, e, lambda i, k: 1e8)
    assert done[1] == pytest.approx(compute0)
    assert done[2] == pytest.approx(2 * compute0)  # waits for the first
    # Two requests offloaded from UAV 0 to UAV 1 share UAV 0's radio: the second K_0 waits.
    tx = 8 * 12288 / 1e8
    compute1 = profile.total_mults / 512e6
    remote = [Timed(1, 0, 0.0, (1,) * 5), Timed(2, 0, 0.0, (1,) * 5)]
    done = simulate(profile, remote, e, lambda i, k: 1e8)
    assert done[1] == pytest.approx(tx + compute1)
    assert done[2] == pytest.approx(max(2 * tx, tx + compute1) + compute1)
    # A later arrival after the swarm is idle sees no queue.
    done = simulate(profile, [Timed(1, 0, 0.0, (0,) * 5), Timed(2, 0, 1.0, (0,) * 5)], e, lambda i, k: 1e8)
    assert done[2] - 1.0 == pytest.approx(compute0)


def _state(requests, scenario=None, cells=(0, 1, 2)):
    scenario = scenario or resolve_scenario(overrides={"net": "lenet", "uavs": 3, "hot_cells": "0"})
    kinds = scenario.device_kinds()
    uavs = tuple(UavState(i, kinds[i], cells[i]) for i in range(len(cells)))
    return SwarmState(scenario, net_profile(scenario.net), 0, uavs, scenario.hot_cells, tuple(requests))


def test_evaluate_predicts_queued_and_isolated_latency():
    reqs = [Request(0, 0, 0, 0.0, 0), Request(1, 0, 0, 0.0, 1)]
    state = _state(reqs)
    plan = SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0,) * 5, 1: (0,) * 5})
    cost = evaluate(state, plan)
    assert cost.feasible
    one = net_profile("lenet").total_mults / DEVICE_KINDS["rpi-560"].mults_per_s
    assert cost.requests[0].isolated_s == pytest.approx(one)
    assert cost.requests[1].predicted_s == pytest.approx(2 * one)
    assert cost.mean_s == pytest.approx(1.5 * one)
    assert cost.total_shared_bytes == 0


def test_violations_name_each_broken_constraint():
    reqs = [Request(0, 0, 0, 0.0, 0)]
    state = _state(reqs)
    assert violations(state, SlotPlan({0: 0, 1: 0, 2: 2}, {0: (0,) * 5})) == ["two UAVs share a cell (8g)"]
    assert "not covered (8h)" in violations(state, SlotPlan({0: 5, 1: 1, 2: 2}, {0: (0,) * 5}))[0]
    assert "(8c)" in violations(state, SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0,) * 4}))[0]
    assert "(8c)" in violations(state, SlotPlan({0: 0, 1: 1, 2: 2}, {}))[0]
    # compute cap: slot of 1 ms gives UAV 2 (256e6/s) a cap of 256,000 mults; LeNet needs 651,720
    tight = resolve_scenario(overrides={"net": "lenet", "uavs": 3, "hot_cells": "0", "slot_s": 1e-3})
    bad = violations(_state(reqs, tight), SlotPlan({0: 0, 1: 1, 2: 2}, {0: (2,) * 5}))
    assert bad == ["UAV 2 takes 651720 mults, cap 256000 per slot (8b)"]
    # memory: a 4 kB budget holds fc3 (850 params = 3,400 bytes) but not fc2 (10,164 params)
    small = resolve_scenario(overrides={"net": "lenet", "uavs": 3, "hot_cells": "0"})
    state = _state(reqs, small)
    tiny = UavState(1, DeviceKind("tiny", 512e6, 4000), 1)
    state = SwarmState(state.scenario, state.profile, 0, (state.uavs[0], tiny, state.uavs[2]), state.hot_cells, state.requests)
    assert violations(state, SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0, 0, 0, 0, 1)})) == []
    assert "(8a)" in violations(state, SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0, 0, 0, 1, 1)}))[0]
    # a misplaced formation does not hide a resource violation
    both = violations(state, SlotPlan({0: 0, 1: 0, 2: 2}, {0: (0, 0, 0, 1, 1)}))
    assert both[0] == "two UAVs share a cell (8g)" and "(8a)" in both[1]


def test_memory_modes_resident_versus_per_request():
    from splitinfer.core.plan import memory_use

    reqs = [Request(0, 0, 0, 0.0, 0), Request(1, 1, 0, 0.0, 0)]
    resident = _state(reqs)
    literal = _state(reqs, resolve_scenario(overrides={"net": "lenet", "uavs": 3, "hot_cells": "0",
                                                       "memory_mode": "per_request"}))
    routes = {0: (0,) * 5, 1: (0,) * 5}
    weights = net_profile("lenet").total_weight_bytes
    assert memory_use(resident, routes)[0] == weights  # one copy of the weights
    assert memory_use(literal, routes)[0] == 2 * weights  # eq. 8a summed over requests


def test_weight_bytes_of_a_layer_set_by_hand():
    from splitinfer.core.caps import held_weight_bytes, within_cap

    m = {1: 600, 2: 100}
    assert held_weight_bytes(m, [1, 1, 2], "resident") == 700  # each distinct layer once
    assert held_weight_bytes(m, [1, 1, 2], "per_request") == 1300  # a copy per request's layer
    assert held_weight_bytes(m, [1, 2], "resident", held=[1]) == 100  # already holding layer 1
    assert within_cap(1e9 * (1 + 1e-13), 1e9) and not within_cap(1e9 * (1 + 1e-11), 1e9)


def test_violations_have_kinds_and_evaluate_skips_only_unscorable_plans():
    reqs = [Request(0, 0, 0, 0.0, 0)]
    state = _state(reqs)
    shared = violations(state, SlotPlan({0: 0, 1: 0, 2: 2}, {0: (0,) * 5}))
    assert [v.kind for v in shared] == ["shared_cell"]
    assert [v.kind for v in violations(state, SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0,) * 4}))] == ["route"]
    assert [v.kind for v in violations(state, SlotPlan({0: 0, 1: 1}, {0: (0,) * 5}))] == ["positions"]
    # a formation breach is still scored; a plan without usable routes is not
    assert set(evaluate(state, SlotPlan({0: 0, 1: 0, 2: 2}, {0: (0,) * 5})).requests) == {0}
    assert evaluate(state, SlotPlan({0: 0, 1: 1, 2: 2}, {0: (0,) * 4})).requests == {}


def test_a_scenario_cannot_be_made_invalid_directly_or_by_replace():
    import dataclasses

    from splitinfer.core.errors import UserError

    with pytest.raises(UserError, match="--uavs must be at least 1"):
        Scenario(uavs=0)
    with pytest.raises(UserError, match="unknown net"):
        dataclasses.replace(Scenario(), net="resnet")
    with pytest.raises(UserError, match="memory_mode"):
        dataclasses.replace(Scenario(), memory_mode="shared")
    # overrides are applied together, so their order never matters
    s = resolve_scenario(overrides={"uavs": "30", "grid.rows": "6", "grid.cols": "6"})
    assert (s.uavs, s.grid.rows) == (30, 6)


def test_mobility_limit_is_checked_against_previous_cells():
    s = resolve_scenario(overrides={"net": "lenet", "uavs": 3, "hot_cells": "", "n_hot_cells": 0, "mobility_cells": 1})
    state = _state([], s, cells=(0, 1, 2))
    assert violations(state, SlotPlan({0: 6, 1: 1, 2: 2}, {})) == []  # diagonal: one cell
    assert violations(state, SlotPlan({0: 12, 1: 1, 2: 2}, {})) == ["UAV 0 moves more than 1 cells"]


def test_scenario_presets_and_overrides():
    paper = resolve_scenario("paper")
    assert paper.channel.bandwidth_hz == 1e3 and paper.clock == "virtual"
    s = resolve_scenario(overrides={"net": "vgg16", "channel.bandwidth_hz": "5e6", "devices": "rpi-256,rpi-560"})
    assert s.channel.bandwidth_hz == 5e6 and s.slot_s == 60.0
    assert [k.name for k in s.device_kinds()] == ["rpi-256", "rpi-560"] * 2 + ["rpi-256"]
    assert Scenario(net="alexnet").slot_s == 4.0


def test_queue_tracker_counts_each_transfer_once_and_queues_fifo():
    from splitinfer.core.latency import QueueTracker

    profile = net_profile("lenet")
    q = QueueTracker(profile, [0, 1])
    rate = lambda i, k: 1e8  # noqa: E731
    tx = 8 * 12288 / 1e8  # K_0 over 100 Mbit/s
    c1 = profile.layers[0].mults / 512e6
    # layer 1 of a request captured on UAV 0 at t=0, placed on UAV 1: one transfer, then compute
    assert q.finish(0, 0.0, 1, 1, rate, 512e6) == pytest.approx(tx + c1)
    assert q.place(0, 0.0, 1, 1, rate, 512e6) == pytest.approx(tx + c1)
    assert q.tx_free[0] == pytest.approx(tx) and q.cpu_free[1] == pytest.approx(tx + c1)
    # a second request from UAV 0 at t=0 waits for the radio, then for UAV 1's compute
    assert q.arrival(0, 0.0, 1, 1, rate) == pytest.approx(2 * tx)
    assert q.place(0, 0.0, 1, 1, rate, 512e6) == pytest.approx(max(2 * tx, tx + c1) + c1)
    # staying on the holder costs no transfer
    assert q.arrival(1, 0.5, 1, 2, rate) == 0.5
