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


def _run(faults, start_method="spawn", **overrides):
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.faults import parse_fault

    scenario = resolve_scenario("default", overrides={**FAULT_OVERRIDES, **overrides})
    # F = 1: auto dilation picks near its cap (100) for the random planner's LeNet routes (0.2 ms a
    # stage over 4-5 UAVs) and would stretch these one-second slots to minutes; faults and recovery
    # do not depend on F.
    return run_launch(LaunchConfig(scenario, planner="random", join_timeout_s=120.0, lease_s=LEASE_S, time_dilation=1.0,
                                   faults=[parse_fault(f, scenario.uavs) for f in faults], start_method=start_method))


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
    # no outsider here: every message of the recovery was well-formed; only the lost or frozen
    # UAVs' late samples may be refused, counted as a former member's
    assert set(r.summary["rejected"]) <= {"former-member"}, r.summary["rejected"]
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


@pytest.fixture(scope="module")
def join_and_restart():
    """UAV 2 joins the running swarm at 0 s; UAV 1 is killed at 3 s and started again at 4 s.
    Workers fork from the fork server, so a (re)start takes milliseconds, not an import of torch."""
    return _run(["join:2@0", "kill:1@3", "join:1@4"], start_method="fork", requests=60, slots=20)


def test_joining_worker_is_used_from_the_slot_after_it_joined(join_and_restart):
    r = join_and_restart
    join = r.summary["faults"]["faults"][0]
    assert join["fault"] == "join:2@0"
    assert join["time_to_join_s"] is not None, "UAV 2 never joined"
    joined_slot = slot_at(r, join["detected_s"])
    recs = r.records
    assert all(x.status == "completed" for x in recs), [x.reason for x in recs if x.status != "completed"]
    assert all(2 not in x.route for x in recs if x.slot < joined_slot)
    assert any(2 in x.route for x in recs if x.slot >= joined_slot)


def test_killed_worker_restarted_mid_run_is_used_again_from_a_later_slot(join_and_restart):
    r = join_and_restart
    kill, restart = r.summary["faults"]["faults"][1:]
    assert (kill["fault"], restart["fault"]) == ("kill:1@3", "join:1@4")
    assert kill["time_to_detect_s"] is not None and "note" not in kill  # it was in the roster when killed
    assert restart["time_to_join_s"] is not None, "the restarted UAV 1 never came back to the roster"
    assert r.summary["faults"]["joined"] == 2 and r.summary["faults"]["joins"] == 2
    gone, back = slot_at(r, kill["detected_s"]), slot_at(r, restart["detected_s"])
    recs = r.records
    assert len({x.id for x in recs}) == 60 and all(x.status == "completed" and x.matches_reference for x in recs)
    assert r.summary["recovery"].get("duplicate_results", 0) == 0
    assert set(r.summary["rejected"]) <= {"former-member"}, r.summary["rejected"]
    assert all(1 not in x.route for x in recs if gone < x.slot < back)  # out of the roster while away
    assert any(1 in x.route for x in recs if x.slot >= back)  # and planned again once back


class _Joiners:
    """The coordinator's rejoin bookkeeping alone (a stand-in for the swarm and hooks)."""

    def __init__(self, lost):
        from splitinfer.runtime.faults import FaultPlan
        from splitinfer.runtime.handshake import Handshake
        from splitinfer.runtime.membership import Membership

        self.sent = []
        hooks = type("H", (), {"worker": lambda *a: None})()
        swarm = type("S", (), {"send": lambda _s, uav, msg: self.sent.append(uav),
                               "sessions": lambda _s: {}})()
        self.handshake = Handshake(swarm, None, None, None, None, type("C", (), {"scenario": None})(), hooks)
        self.handshake.message = lambda roster, **kw: b"configure"
        self.f = Membership(swarm, None, self.handshake, FaultPlan(), hooks, kinds=[None] * 4)
        self.f.hold_back(set(lost))


def test_a_joiner_that_missed_only_a_peer_lost_meanwhile_joins_one_missing_a_living_peer_waits_again():
    j = _Joiners(lost={1, 2, 3})
    f = j.f
    f.serve()
    f.on_hello(1)
    f.on_hello(2)
    f.on_hello(3)
    assert j.sent == [1, 2, 3]  # each configured again at its hello
    configured = {1: {"uav": 1, "ok": False, "unmatched": ["splitinfer/swarm/data/3"]},  # 3 is lost too
                  2: {"uav": 2, "ok": False, "unmatched": ["splitinfer/swarm/ctl/0"]},  # 0 is alive
                  3: {"uav": 3, "ok": False, "reason": "UAV 3 could not load its net: no file"}}
    for uav, answer in configured.items():
        j.handshake.answered(uav, answer)
    assert f.admit_joiners() == [1]
    assert f.lost == {2, 3} and j.sent == [1, 2, 3, 2]  # UAV 2 configured again, UAV 3 stays out
    assert 2 in f.joining and 3 not in f.joining
    j.handshake.answered(2, {"uav": 2, "ok": True})
    assert f.admit_joiners() == [2]


def test_a_restart_waits_for_the_killed_process_to_be_reaped():
    from splitinfer.runtime.faults import FaultPlan, parse_fault

    running, started = {1: 4242}, []
    plan = FaultPlan([parse_fault("join:1@0", 3)])
    plan.begin(started.append, running.get, in_roster=lambda uav: False)
    plan.tick()
    assert started == [] and plan.faults[0].injected_s is None  # its killed process is still there
    del running[1]
    plan.tick()
    assert started == [1] and plan.faults[0].injected_s is not None and not plan.faults[0].note
