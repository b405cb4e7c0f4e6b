"""Workers that die, freeze and join mid-run, with real processes (3-UAV LeNet swarms).

Radio links are slowed (bandwidth 500 kHz: 10-70 ms a hop) so requests are in flight when a
fault hits; the random planner spreads their layers over every UAV.
"""
from __future__ import annotations

import bisect

import pytest

LEASE_S = 1.0
FAULT_OVERRIDES = {"net": "lenet", "uavs": 3, "requests": 64, "slots": 8, "slot_s": 1.0, "seed": 5,
                   "channel.bandwidth_hz": 5e5}


def slot_at(result, t: float) -> int:
    """The slot running ``t`` seconds after the first slot began."""
    return bisect.bisect_right(result.summary["slot_starts_s"], t) - 1


def _run(faults, **overrides):
    from splitinfer.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.faults import parse_fault

    scenario = resolve_scenario("default", overrides={**FAULT_OVERRIDES, **overrides})
    # F = 1: auto dilation picks near its cap (100) for the random planner's LeNet routes (0.2 ms a
    # stage over 4-5 UAVs) and would stretch these one-second slots to minutes; faults and recovery
    # do not depend on F.
    return run_launch(LaunchConfig(scenario, planner="random", join_timeout_s=120.0, lease_s=LEASE_S, time_dilation=1.0,
                                   faults=[parse_fault(f, scenario.uavs) for f in faults]))


@pytest.fixture(scope="module")
def kill_and_freeze():
    """UAV 1 killed at 1.5 s; UAV 2 frozen at 3.5 s for 1.5 s (it thaws and rejoins)."""
    return _run(["kill:1@1.5", "freeze:2@3.5+1.5"])


def test_killed_worker_in_flight_requests_complete_elsewhere(kill_and_freeze):
    r = kill_and_freeze
    recs = r.records
    assert len(recs) == 64 and len({x.id for x in recs}) == 64
    assert [x.id for x in recs if x.status != "completed"] == [], [x.reason for x in recs if x.status != "completed"]
    assert all(x.matches_reference for x in recs)  # lost: 0, and every decision is the unsplit model's
    rec = r.summary["recovery"]
    assert rec.get("duplicate_results", 0) == 0  # completed once each
    assert rec["resumed"] >= 1  # at least one went on from an activation a living UAV held
    moved = [x for x in recs if x.rerouted]
    assert moved and all(1 not in x.route for x in moved)
    kill = r.summary["faults"]["faults"][0]
    assert kill["fault"] == "kill:1@1.5" and kill["time_to_detect_s"] is not None and kill["time_to_detect_s"] < 1.0
    # after the kill, no slot plans UAV 1 again (it never came back)
    assert all(1 not in x.route for x in recs if x.slot > slot_at(r, kill["injected_s"]))


def test_frozen_worker_is_detected_within_the_lease_and_rejoins(kill_and_freeze):
    r = kill_and_freeze
    freeze = r.summary["faults"]["faults"][1]
    assert freeze["fault"] == "freeze:2@3.5+1.5"
    assert freeze["time_to_detect_s"] is not None
    assert freeze["time_to_detect_s"] <= LEASE_S * 1.5 + 0.3  # the lease, plus scheduling on a busy host
    frozen_slot = slot_at(r, freeze["injected_s"])
    # while frozen (the slot after the one it froze in), nothing is planned through it ...
    assert all(2 not in x.route for x in r.records if x.slot == frozen_slot + 1)
    # ... and once thawed it says hello again and is used in a later slot
    assert any(2 in x.route for x in r.records if x.slot > frozen_slot + 1)


def test_joining_worker_is_used_from_the_slot_after_it_joined():
    r = _run(["join:2@0"], requests=40, slots=40, slot_s=1.0)  # a fresh worker takes 10-30 s to start here
    join = r.summary["faults"]["faults"][0]
    assert join["time_to_join_s"] is not None, "UAV 2 never joined"
    joined_slot = slot_at(r, join["detected_s"])
    recs = r.records
    assert all(x.status == "completed" for x in recs), [x.reason for x in recs if x.status != "completed"]
    assert all(2 not in x.route for x in recs if x.slot < joined_slot)
    assert any(2 in x.route for x in recs if x.slot >= joined_slot)
