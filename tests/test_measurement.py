"""Measurement you can trust: absorbed host lag counted, the virtual clock equal to the model,
time dilation, the native backend, and memory really held (real worker processes over Zenoh)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import ROOT, stop_all

HOLD_S = 0.05  # far past any LeNet stage's slack (all under 3 ms)
HELD_SECRET = "held-frames-test-secret"


@pytest.fixture
def held_frames_swarm():
    """Two real workers; UAV 0's transport holds the last chunk of every frame it sends for HOLD_S."""
    from devices.zconf import free_tcp_port

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SPLITINFER_SECRET": HELD_SECRET}
    cmds = [[sys.executable, str(ROOT / "tests" / "held_frames_worker.py"), str(HOLD_S)],
            [sys.executable, "-m", "splitinfer", "worker"]]
    procs = [subprocess.Popen([*cmd, "--uav-id", str(uav), "--device", "rpi-560", "--connect", hub,
                               "--swarm", "t-held"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for uav, cmd in enumerate(cmds)]
    try:
        yield hub
    finally:
        stop_all(procs)


def test_a_frame_held_in_delivery_shows_in_absorbed_lag_and_past_the_slack_in_measured(held_frames_swarm):
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 2, "requests": 8, "slots": 2,
                                                      "devices": "rpi-560", "n_hot_cells": 1, "seed": 4})
    result = run_launch(LaunchConfig(scenario, planner="random", external=True, listen=held_frames_swarm,
                                     swarm="t-held", time_dilation=1.0, secret=HELD_SECRET.encode()))
    recs = result.records
    assert all(r.status == "completed" for r in recs), [r.reason for r in recs]
    held = [r for r in recs if any(h["k"] == "tx" and h["from"] == 0 for h in r.hops)]
    assert held, "the seed should send some activation from UAV 0"
    for r in held:
        for h in r.hops:
            if h["k"] == "tx" and h["from"] == 0:
                assert h["lag_s"] >= HOLD_S * 0.95  # counted on the hop ...
        assert r.lag_s >= HOLD_S * 0.95  # ... and in the request's sum
        # the hold is far past the slack of what follows it: the timeline slipped, measured_s shows it
        assert r.measured_s >= r.predicted_s + HOLD_S * 0.95 - r.isolated_s
    s = result.summary
    assert s["absorbed_lag"]["hop_max_s"] >= HOLD_S * 0.95
    assert s["late_jobs"] >= 1
    assert s["warnings"] and "absorbed host lag" in s["warnings"][0]


def test_virtual_clock_serves_in_readiness_order_so_modeled_equals_predicted():
    """The paper preset's 1 kHz links make every hop seconds long: a slot's requests overlap
    heavily, and the random planner crosses them over every UAV."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("paper", overrides={"net": "lenet", "uavs": 3, "requests": 14, "slots": 2,
                                                    "seed": 5})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm="t-virtual"))
    recs = result.records
    assert all(r.status == "completed" for r in recs), [r.reason for r in recs]
    queued = [r for r in recs if r.predicted_s > 1.5 * r.isolated_s]
    assert len(queued) >= 3, "the workload should queue requests behind each other"
    for r in recs:
        assert r.measured_s == pytest.approx(r.predicted_s, rel=1e-9, abs=1e-12), r.id
    assert result.summary["clock"] == "modeled" and result.summary["median_ratio"] == pytest.approx(1.0)


def test_native_backend_neither_throttles_nor_paces(tmp_path):
    """A device kind a thousand times slower than the host and a 1 kHz channel: emulated, one
    LeNet request would take many seconds; native runs at the host's speed."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 2, "requests": 4, "slots": 1,
                                                      "n_hot_cells": 1, "seed": 2, "channel.bandwidth_hz": 1e3})
    result = run_launch(LaunchConfig(scenario, planner="random", backend="native", swarm="t-native"))
    recs = result.records
    assert all(r.status == "completed" and r.matches_reference for r in recs), [r.reason for r in recs]
    assert result.summary["clock"] == "native" and result.summary["dilation"] == 1.0
    for r in recs:
        assert r.measured_s < r.predicted_s / 5  # nothing waited for the 1 kHz radio
        for h in r.hops:
            assert h["end"] >= h["start"]
            if h["k"] == "cpu":  # the job took what the host took, not c_j / e_i
                assert h["end"] - h["start"] < h["real_s"] + 0.5
    assert result.summary["late_jobs"] == result.summary["late_transfers"] == 0


def test_auto_dilation_picks_the_smallest_factor_that_keeps_n_hops_overhead_under_two_percent():
    from splitinfer.runtime.dilation import MAX_AUTO, choose

    f, why = choose(0.0001, (0.010, 1, 0.010))  # 0.1 ms against 10 ms a stage: 1 % already
    assert f == 1.0 and "F = 1" in why
    f, why = choose(0.0001, (0.001, 3, 0.003))  # 10 % at F = 1: F = 5 gives exactly 2 %
    assert f == 5.0 and "0.100 ms" in why and "3 stages in 3.000 ms" in why
    f, why = choose(0.001, (0.000001, 1, 0.000001))
    assert f == MAX_AUTO and "cap" in why
    # the tail: a p95 round trip of 1 ms against 3 stages of 1 ms needs n h95 / F < 10 %: F = 10
    f, why = choose(0.0001, (0.001, 3, 0.003), tail_s=0.001)
    assert f == 10.0 and "p95 1.000 ms" in why
    assert choose(0.0001, (0.001, 3, 0.003), tail_s=0.0002)[0] == 5.0  # the median bound decides


def test_auto_dilation_keys_on_time_per_stage_of_a_request_not_its_shortest_layer():
    """A LeNet route that leaves fc3 (microseconds) alone on a second UAV: the request pays the
    host's cost once per stage, so F follows its latency over its stages, not fc3's duration."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.costs import net_profile
    from splitinfer.core.latency import stages
    from splitinfer.core.plan import Request, SlotPlan, SwarmState, UavState, rate_fn
    from splitinfer.runtime.dilation import MAX_AUTO, choose, time_per_stage

    s = resolve_scenario("default", overrides={"net": "lenet", "uavs": 2, "seed": 0})
    profile = net_profile("lenet")
    kinds = s.device_kinds()
    n = len(profile.layers)
    state = SwarmState(s, profile, 0, tuple(UavState(u, kinds[u], u) for u in range(2)), (0,),
                       (Request(0, 0, 0, 0.0, 0), Request(1, 0, 0, 0.0, 0)))
    plan = SlotPlan({0: 0, 1: 1}, {0: (0,) * n, 1: (0,) * (n - 1) + (1,)})
    chain = stages(profile, 0, plan.routes[1], state.mults_per_s(), rate_fn(state, plan.positions))
    assert len(chain) == 3 and min(c.duration_s for c in chain) < 1e-5  # fc3 alone: microseconds
    t, stages_n, total = time_per_stage(state, plan)
    assert stages_n == 3 and total == pytest.approx(sum(c.duration_s for c in chain))
    assert t == pytest.approx(total / 3)  # the split request: less time per stage than the whole one
    f, why = choose(0.0004, (t, stages_n, total))
    assert f < MAX_AUTO and f == pytest.approx(-(-0.0004 // (0.02 * t)), abs=1)
    assert "3 stages" in why


def test_a_worker_refuses_when_the_tensors_it_would_hold_exceed_its_budget():
    """Real bytes, not the m_j the coordinator sent: here the coordinator's accounting says 0."""
    from devices.uav import Uav
    from splitinfer.core.config import DEVICE_KINDS
    from splitinfer.core.costs import net_profile
    from splitinfer.core.nets import unit_specs
    from splitinfer.core.messages import decode_msg

    class Recorder:
        def __init__(self):
            self.up = []

        def send_up(self, message, payload=None):
            self.up.append(decode_msg(message))

        def send_chunk(self, *a):
            raise AssertionError("nothing is sent")

        send_ctl = send_chunk

    profile = net_profile("lenet")
    fc1 = profile.layers[2]  # 48,120 parameters: 192,480 bytes
    t = Recorder()
    uav = Uav(0, DEVICE_KINDS["rpi-560"], t, memory_bytes=fc1.weight_bytes - 1)
    uav.start()
    try:
        uav.configure({"run": "r", "net": "lenet", "seed": 0, "weights": {"mode": "seed"}, "clock": "real",
                       "specs": [s.to_json() for s in unit_specs("lenet")],
                       "mults": {str(l.index): l.mults for l in profile.layers},
                       "weight_bytes": {str(l.index): 0 for l in profile.layers},  # accounting that lies
                       "in_shapes": {"1": list(profile.input_shape),
                                     **{str(l.index + 1): list(l.out_shape) for l in profile.layers[:-1]}},
                       "channel": {}, "grid": {}, "memory_mode": "resident"})
        uav.enter_slot({"slot": 0, "positions": {"0": 0}, "hold": [3], "uses": [3]})
        reply = t.up[-1]
        assert reply["type"] == "slot_ready" and reply["ok"] is False
        assert reply["weight_bytes"] == 0 and reply["real_weight_bytes"] == fc1.weight_bytes
        assert "weight tensors" in reply["reason"] and not uav.layers.units
        uav.memory_bytes = fc1.weight_bytes  # now it fits
        uav.enter_slot({"slot": 1, "positions": {"0": 0}, "hold": [3], "uses": [3]})
        reply = t.up[-1]
        assert reply["ok"] is True and reply["real_weight_bytes"] == fc1.weight_bytes
        assert reply["pss_bytes"] > 0 and reply["rss_bytes"] >= reply["pss_bytes"]
    finally:
        uav.stop()
        uav.join()


def test_a_rerouted_frame_waits_its_turn_under_the_virtual_clock():
    """After a UAV is lost, the frame a worker held for it is sent on along the new route: under
    the virtual clock that is a new stage, parked and announced like any other (the coordinator
    releases it in the swarm's order of readiness), not queued straight to the radio."""
    from devices.clock import VirtualClock
    from devices.queues import Transfer
    from devices.uav import Uav
    from splitinfer.core.config import DEVICE_KINDS
    from splitinfer.core.messages import decode_msg
    from splitinfer.core.wire import FrameHeader

    class Recorder:
        def __init__(self):
            self.up = []

        def send_up(self, message, payload=None):
            self.up.append(decode_msg(message))

    uav = Uav(0, DEVICE_KINDS["rpi-560"], Recorder())  # not started: nothing drains its queues
    uav.clock, uav.n_layers = VirtualClock(), 5
    h = FrameHeader(run="r", request=7, source=0, route=(0, 0, 1, 1, 1), layer=2, dtype="float32",
                    shape=(1, 4), length=16, sender=0, dest=1, capture_t=0.0, ready_t=0.25)
    uav.custody.held[(7, 2)] = Transfer(h, b"\0" * 16, 0.25, [])
    uav.reroute(7, (0, 0, 2, 2, 2))  # UAV 1 is gone: layer 3 on goes to UAV 2
    assert not uav.staging.radio._heap and not uav.staging.compute._heap  # parked, not queued
    ready = [m for m in uav.transport.up if m["type"] == "ready"]
    assert ready == [dict(ready[0], request=7, uav=0, ready_t=0.25)]
    uav.staging.release(7)  # the coordinator's "go"
    assert len(uav.staging.radio._heap) == 1 and uav.staging.radio._heap[0].item.header.dest == 2
    uav.reroute(7, (0, 0, 0, 0, 0))  # ... and if the rest is this UAV's own: a parked compute job
    assert 7 in uav.staging.parked and uav.staging.parked[7][0] is uav.staging.compute


def test_a_uav_lost_under_the_virtual_clock_recovery_keeps_readiness_order():
    """The virtual clock with a worker killed mid-slot: every request completes (resumed or
    captured again through the coordinator's readiness order), and the next slot, planned
    without the lost UAV, is modeled exactly as predicted."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.faults import parse_fault

    import bisect

    # 12 slots: a virtual slot takes 0.07-0.3 s of wall time on these hosts, so the kill at 0.3 s
    # lands in slot 1-4 and slots planned after it remain (with 4 slots a fast host finished them first)
    scenario = resolve_scenario("paper", overrides={"net": "lenet", "uavs": 3, "requests": 80, "slots": 12,
                                                    "seed": 5})
    result = run_launch(LaunchConfig(scenario, planner="random", swarm="t-virtual-kill", slot_timeout_s=20.0,
                                     faults=[parse_fault("kill:1@0.3", 3)]))
    recs = result.records
    assert all(r.status == "completed" for r in recs), [r.reason for r in recs if r.status != "completed"]
    assert result.summary["recovery"]["rerouted"] >= 1, "the kill should land while a slot's requests run"
    # which slot the kill hit depends on the host's speed: the slots after the one it was detected
    # in are planned without UAV 1
    kill = result.summary["faults"]["faults"][0]
    hit = bisect.bisect_right(result.summary["slot_starts_s"], kill["detected_s"]) - 1
    after = [r for r in recs if r.slot > hit]
    assert after and all(1 not in r.route for r in after), hit
    for r in after:
        assert r.measured_s == pytest.approx(r.predicted_s, rel=1e-9, abs=1e-12), r.id


def test_a_swarm_switches_dilation_between_sessions():
    """benchmarks/fidelity.py runs auto and F = 1 on one swarm: the next session's F is set and checked."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.coordinator import Coordinator, LaunchConfig

    c = Coordinator(LaunchConfig(resolve_scenario("default", overrides={"net": "lenet", "uavs": 2})))
    c.use_dilation(30.0)
    assert c.dilation == 30.0 and "asked for" in c.dilation_why and c.figures_label() == "measured at 30x dilation"
    c.use_dilation("auto")  # chosen again in the next session's first slot
    assert c.dilation == 1.0 and c.dilation_why == "" and c.conf.time_dilation == "auto"
    with pytest.raises(UserError):
        c.use_dilation(0.5)
