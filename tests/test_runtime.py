"""The runtime with real processes: worker subprocesses exchanging real activations over Zenoh.

Timing targets live in benchmarks/fidelity.py; these tests check behaviour that could break:
decisions equal to the unsplit model bitwise, every byte counted at both ends, transfers paced
no faster than rho, refusals reported, every request a record, and no process left behind.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, alive, cli, descendants, kill_leftovers, launch_until_first_slot, stop_all, wait_gone


def test_swarm_completes_every_request_with_reference_logits(lenet_swarm_run):
    result = lenet_swarm_run
    recs = result.records
    assert len(recs) == 12
    assert all(r.status == "completed" for r in recs), [r.reason for r in recs if r.status != "completed"]
    assert all(r.matches_reference is True for r in recs)
    assert all(r.decided is not None and 0 <= r.decided < 10 for r in recs)
    assert sum(1 for r in recs if r.decided == r.label) >= 10  # the bundled LeNet is trained


def test_bytes_counted_by_sender_equal_bytes_counted_by_receiver(lenet_swarm_run):
    recs = lenet_swarm_run.records
    hops = sum(len(r.bytes_sent) for r in recs)
    assert hops >= 12  # the random planner moves activations between UAVs
    for r in recs:
        assert r.bytes_sent == r.bytes_received
        assert sum(r.bytes_sent) == r.predicted_bytes  # the cost model's shared bytes, counted for real
    s = lenet_swarm_run.summary
    assert s["shared_bytes_sent"] == s["shared_bytes_received"] == s["shared_bytes_predicted"] > 0
    # per-worker totals agree with the per-request ones
    sent = sum(w["bytes_sent"] for w in s["workers"].values())
    received = sum(w["bytes_received"] for w in s["workers"].values())
    assert sent == received == s["shared_bytes_sent"]
    assert all(w["held_frames"] == 0 for w in s["workers"].values())  # every hop was acknowledged


def _rate_by_hand(cells: dict, a: int, b: int) -> float:
    """rho between UAVs a and b of the default channel (20 MHz, 0.1 W, h0 1e-3, noise 7.9e-9 W,
    no interference) on the 5x5 grid of 20 m cells: B log2(1 + P h0 / d^2 / N)."""
    (ra, ca), (rb, cb) = divmod(cells[a], 5), divmod(cells[b], 5)
    d2 = max((20.0 * (ca - cb)) ** 2 + (20.0 * (ra - rb)) ** 2, 1.0)
    return 20e6 * math.log2(1 + 0.1 * 1e-3 / d2 / 7.9e-9)


def test_transfers_are_paced_at_the_channel_rate(lenet_swarm_run):
    from splitinfer.core.costs import net_profile

    profile = net_profile("lenet")
    n = 0
    for r in lenet_swarm_run.records:
        for h in r.hops:
            if h["k"] != "tx":
                continue
            n += 1
            rate = _rate_by_hand(r.positions, h["from"], h["to"])
            size = 3 * 32 * 32 * 4 if h["layer"] == 0 else profile.layers[h["layer"] - 1].out_bytes
            assert h["rho_bps"] == pytest.approx(rate, rel=1e-12)
            assert h["bytes_sent"] == size
            airtime = 8 * size / rate
            # the emulated link takes 8 K / rho, and the receiver's own stamp of the last byte is
            # never before the emulated radio could have sent it
            assert h["end"] - h["start"] == pytest.approx(airtime, abs=2e-6)
            assert h["arrived"] - h["start"] >= airtime * 0.999
    assert n >= 12


#: Airtimes worked out by hand, in microseconds, for the default channel (B = 20 MHz, P = 0.1 W,
#: h0 = 1e-3, N = 7.9e-9 W) on 20 m cells: a frame of K bytes between UAVs d cells apart takes
#: 8 K / (B log2(1 + P h0 / (400 d^2) / N)). E.g. the 12,288-byte image over 2 cells (40 m):
#: SNR = 1e-4 / (1600 * 7.9e-9) = 7.911, rate = 20e6 * log2(8.911) = 63.11 Mbit/s,
#: 98,304 bits / 63.11 Mbit/s = 1557.6 us. Keyed by (bytes, squared distance in cells).
AIRTIME_US_BY_HAND = {
    (12288, 4): 1557.6, (12288, 9): 2259.8, (12288, 13): 2761.3, (12288, 17): 3240.6, (12288, 20): 3591.3,
    (4704, 4): 596.3, (4704, 9): 865.1, (4704, 13): 1057.1, (4704, 17): 1240.5, (4704, 20): 1374.8,
    (1600, 4): 202.8, (1600, 9): 294.2, (1600, 13): 359.5, (1600, 17): 421.9, (1600, 20): 467.6,
}


def test_the_emulated_radio_takes_the_airtime_worked_out_by_hand(lenet_swarm_run):
    checked = 0
    for r in lenet_swarm_run.records:
        for h in r.hops:
            if h["k"] != "tx":
                continue
            (ra, ca), (rb, cb) = divmod(r.positions[h["from"]], 5), divmod(r.positions[h["to"]], 5)
            by_hand = AIRTIME_US_BY_HAND.get((h["bytes_sent"], (ra - rb) ** 2 + (ca - cb) ** 2))
            if by_hand is not None:
                assert (h["end"] - h["start"]) * 1e6 == pytest.approx(by_hand, abs=0.1)
                checked += 1
    assert checked >= 5  # the seeded random plan sends images and activations over several distances


def test_route_follows_the_plan_and_compute_is_throttled(lenet_swarm_run):
    from splitinfer.core.costs import net_profile
    from splitinfer.core.latency import segments

    profile = net_profile("lenet")
    kinds = lenet_swarm_run.config["scenario"]["devices"]
    e = {"rpi-560": 560e6, "rpi-512": 512e6, "rpi-256": 256e6}
    for r in lenet_swarm_run.records:
        cpu = [h for h in r.hops if h["k"] == "cpu"]
        assert [(h["uav"], tuple(h["layers"])) for h in cpu] == segments(r.route)
        modeled = sum(sum(profile.layers[j - 1].mults for j in h["layers"]) / e[kinds[h["uav"] % len(kinds)]]
                      for h in cpu)
        # capture (source UAV's clock) to decision (last UAV's clock): never faster than the
        # emulated devices' compute plus the radio's airtime, whatever the workers reported
        assert r.measured_s >= r.isolated_s * 0.999 >= modeled * 0.999


def test_record_json_has_the_documented_fields(lenet_swarm_run):
    d = json.loads(json.dumps(lenet_swarm_run.to_json()))
    assert set(d) == {"config", "requests", "summary"}
    for r in d["requests"]:
        for key in ("id", "source", "route", "status", "reason", "predicted_s", "measured_s", "bytes_sent",
                    "bytes_received", "matches_reference", "positions"):
            assert key in r
    for key in ("completed", "failed", "measured_p50_s", "measured_p95_s", "predicted_p50_s", "predicted_p95_s",
                "ratio_p50", "shared_bytes_sent", "overruns"):
        assert key in d["summary"]
    assert d["summary"]["clock"].startswith("measured")  # "measured at F x dilation" under --time-dilation


def test_the_reference_check_catches_one_tampered_logit():
    """matches_reference is True for the unsplit model's own logits, False when one logit is one
    float step off, and not set on a failed request."""
    import numpy as np
    import torch

    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.images import image_set
    from splitinfer.core.split_net import build_split_net
    from splitinfer.runtime.records import RequestRecord
    from splitinfer.runtime.reference import check_reference

    s = resolve_scenario(overrides={"net": "lenet", "seed": 2})
    images = image_set("lenet", 2).images
    with torch.inference_mode():
        good = build_split_net("lenet", 2, None).reference(images[5])
    tampered = good.clone()
    tampered[0, 3] = float(np.nextafter(np.float32(tampered[0, 3]), np.float32(np.inf)))

    def record(i: int, status: str) -> RequestRecord:
        return RequestRecord(id=i, slot=0, source=0, image=5, route=[0] * 5, positions={0: 0}, predicted_s=0.0,
                             isolated_s=0.0, predicted_bytes=0, status=status)

    records = [record(0, "completed"), record(1, "completed"), record(2, "failed")]
    check_reference(s, records, images, {0: good.clone(), 1: tampered})
    assert [r.matches_reference for r in records] == [True, False, None]


def test_no_worker_survives_the_run(lenet_swarm_run):
    pids = [w["pid"] for w in lenet_swarm_run.config["workers"].values()]
    assert len(pids) == 3
    assert not [p for p in pids if alive(p)]


#: The same two UAVs as two worker processes, or as one process hosting both (devices.worker groups).
EXTERNAL_LAYOUTS = {
    "two processes": [["--uav-id", "0"], ["--uav-id", "1", "--memory-mib", "0.05"]],
    "one process": [["--uav-id", "0", "--uav-id", "1", "--memory-mib", "512", "--memory-mib", "0.05"]],
}


@pytest.fixture(params=list(EXTERNAL_LAYOUTS))
def external_workers(request):
    """'splitinfer worker' processes started by hand; UAV 1 has too little memory for LeNet's fc1."""
    from devices.zconf import free_tcp_port

    port = free_tcp_port()
    hub = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SPLITINFER_SECRET": EXTERNAL_SECRET}
    procs = []
    try:
        for flags in EXTERNAL_LAYOUTS[request.param]:
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "splitinfer", "worker", *flags, "--device", "rpi-560",
                 "--connect", hub, "--swarm", "t-ext"],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        yield hub, procs
    finally:
        stop_all(procs)


EXTERNAL_SECRET = "external-workers-test-secret"


def test_external_workers_join_and_the_planner_uses_the_budget_they_report(external_workers):
    """UAV 1 reports 0.05 MiB for weights: no plan gives it more, so nothing is refused or fails."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.costs import net_profile
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    hub, procs = external_workers
    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 2, "requests": 10, "slots": 2,
                                                      "devices": "rpi-560", "n_hot_cells": 1, "seed": 1})
    result = run_launch(LaunchConfig(scenario, external=True, listen=hub, swarm="t-ext", join_timeout_s=90.0,
                                     secret=EXTERNAL_SECRET.encode()))
    recs = result.records
    assert len(recs) == 10 and all(r.status == "completed" and r.matches_reference for r in recs), \
        [r.reason for r in recs if r.status != "completed"]
    assert result.config["workers"]["1"]["memory_bytes"] == int(0.05 * (1 << 20))
    layers = net_profile("lenet").layers
    for slot in range(2):  # the device table says 512 MiB; the worker said 0.05 MiB, and that is used
        on_1 = {j for r in recs if r.slot == slot for j, u in enumerate(r.route, start=1) if u == 1}
        assert sum(layers[j - 1].weight_bytes for j in on_1) <= int(0.05 * (1 << 20))
    assert any(r.route.count(0) == len(r.route) for r in recs)  # fc layers stay on UAV 0
    assert result.config["external_workers"] is True
    # one UAV fails on its own, also while its process-mate serves
    assert len({w["pid"] for w in result.config["workers"].values()}) == len(procs)
    for p in procs:  # the coordinator told the external workers to stop
        assert p.wait(timeout=15) == 0
    for p in procs:  # and each said whom it joined and when its first slot came
        err = p.stderr.read().decode()
        assert f"joined swarm 't-ext': coordinator at {hub}" in err and "first slot (slot 0)" in err, err


def test_launch_cli_runs_writes_json_and_leaves_nothing_running(tmp_path):
    out = tmp_path / "run.json"
    proc = cli("launch", "--net", "lenet", "--uavs", "3", "--requests", "6", "--slots", "2", "--seed", "2",
               "--record", str(out), timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "6 completed, 0 failed" in proc.stdout
    assert "swarm ready" in proc.stderr
    d = json.loads(out.read_text())
    assert [r["status"] for r in d["requests"]] == ["completed"] * 6
    assert all(r["matches_reference"] for r in d["requests"])
    pids = [w["pid"] for w in d["config"]["workers"].values()]
    assert len(pids) == 3 and not [p for p in pids if alive(p)]


def test_virtual_clock_labels_modeled_figures_and_does_not_sleep(tmp_path):
    out = tmp_path / "paper.json"
    start = time.monotonic()
    proc = cli("launch", "--net", "lenet", "--uavs", "3", "--preset", "paper", "--planner", "random",
               "--requests", "4", "--slots", "1", "--record", str(out), timeout=180)
    wall = time.monotonic() - start
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "(modeled)" in proc.stdout
    d = json.loads(out.read_text())
    assert d["summary"]["clock"] == "modeled" and d["config"]["figures"] == "modeled"
    modeled = sum(r["measured_s"] for r in d["requests"])
    assert modeled > wall  # 1 kHz links: modeled hops take seconds each, none of it slept
    assert all(r["matches_reference"] for r in d["requests"])
    assert all(r["bytes_sent"] == r["bytes_received"] for r in d["requests"])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_launch_and_every_worker(sig):
    proc = launch_until_first_slot("--net", "lenet", "--uavs", "3", "--requests", "2000", "--slots", "100",
                                   "--slot-s", "1")
    workers: list[int] = []
    try:
        workers = descendants(proc.pid)  # the fork server and its 3 workers
        assert len(workers) == 4
        proc.send_signal(sig)
        proc.wait(timeout=60)  # a hang guard; how fast it stops is benchmarks' business
        assert proc.returncode != 0
        assert wait_gone(workers, timeout=60) == []
    finally:
        kill_leftovers(proc, workers)


def test_bad_input_is_one_line_and_nonzero():
    proc = cli("launch", "--uavs", "0", timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    proc = cli("worker", "--uav-id", "0", "--device", "rpi-560", "--connect", "nowhere", timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "endpoint" in proc.stderr


def test_a_worker_that_cannot_load_its_net_is_reported_at_once(tmp_path):
    """A weights file a worker cannot read fails the launch with the worker's reason, not a timeout."""
    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a state dict")
    scenario = resolve_scenario(overrides={"net": "lenet", "uavs": 2, "n_hot_cells": 1, "requests": 2,
                                           "slots": 1, "weights": str(bad)})
    # the worker's own reason, not the coordinator's fallback after its configure deadline
    with pytest.raises(UserError, match="could not load its net: cannot read weights file"):
        run_launch(LaunchConfig(scenario, planner="greedy", swarm="t-badweights"))


class _Hooks:
    """Observation hooks that act on the swarm at a given moment of the run (see Hooks)."""

    def __init__(self) -> None:
        self.coord = None
        self.slot_now = -1

    def phase(self, text: str) -> None: ...
    def worker(self, uav: int, state: str, detail: str = "") -> None: ...
    def planned(self, slot: int, state, plan, cost) -> None: ...
    def request(self, record) -> None: ...
    def close(self) -> None: ...

    def slot(self, slot: int, n_slots: int, n_requests: int) -> None:
        self.slot_now = slot

    def proc(self, uav: int):
        return self.coord.swarm.procs[uav]


def _run_with(hooks, slots: int = 3, **over):
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import Coordinator, LaunchConfig

    scenario = resolve_scenario(overrides={"net": "lenet", "uavs": 3, "requests": 4 * slots, "slots": slots,
                                           "slot_s": 0.02, "seed": 3})
    coord = Coordinator(LaunchConfig(scenario, planner="random", join_timeout_s=90.0, **over), hooks)
    hooks.coord = coord
    return coord.run()


def _touches(r, uav: int) -> bool:
    return r.source == uav or uav in r.route


def test_a_worker_lost_mid_run_fails_its_requests_with_the_cause_and_the_run_goes_on():
    class KillUav1(_Hooks):
        """SIGKILL UAV 1's worker once it confirmed slot 1: that slot's requests through it are pending."""

        pending = None

        def worker(self, uav: int, state: str, detail: str = "") -> None:
            if uav == 1 and state == "ready" and detail.startswith("holds") and self.slot_now == 1:
                self.pending = [r.id for r in self.coord.records.values() if r.slot == 1 and _touches(r, 1)]
                self.proc(1).kill()
                self.proc(1).wait()

    hooks = KillUav1()
    result = _run_with(hooks)
    recs = result.records
    assert hooks.pending  # the seed routes some of slot 1's requests through UAV 1
    assert len(recs) == 12 and all(r.status in ("completed", "failed") for r in recs)
    assert all(r.status == "completed" for r in recs if r.slot == 0)
    failed = [r for r in recs if r.status == "failed"]
    assert all(_touches(r, 1) for r in failed)
    for r in failed:  # the loss is detected and named, not waited out
        assert "UAV 1" in r.reason and "timeout" not in r.reason, r.reason
    by_id = {r.id: r for r in recs}
    assert all(by_id[i].status == "failed" or by_id[i].matches_reference for i in hooks.pending)
    assert all(r.status == "failed" for r in recs if r.slot == 2 and r.source == 1)  # its camera is gone
    assert all(r.matches_reference for r in recs if r.status == "completed")
    pids = [w["pid"] for w in result.config["workers"].values()]
    assert wait_gone(pids, timeout=30) == []


def test_the_slot_timeout_fails_requests_a_frozen_worker_holds():
    class FreezeUav1(_Hooks):
        """SIGSTOP UAV 1 once it confirmed slot 1 (so the slot starts), SIGCONT when the run ends."""

        frozen = False

        def worker(self, uav: int, state: str, detail: str = "") -> None:
            if uav == 1 and state == "ready" and detail.startswith("holds") and self.slot_now == 1:
                os.kill(self.proc(1).pid, signal.SIGSTOP)
                self.frozen = True

        def phase(self, text: str) -> None:
            if self.frozen and text.startswith("stopping"):
                os.kill(self.proc(1).pid, signal.SIGCONT)

    hooks = FreezeUav1()
    # the last slot, and a lease long enough that the frozen worker is not dropped first
    result = _run_with(hooks, slots=2, slot_timeout_s=5.0, lease_s=60.0)
    recs = result.records
    assert hooks.frozen
    held = [r for r in recs if r.slot == 1 and _touches(r, 1)]
    assert held
    for r in held:
        assert r.status == "failed"
        assert r.reason == "timeout: no decision within 5.0 s after the slot's last capture"
    assert all(r.status == "completed" for r in recs if r.slot == 0)
    assert all(r.status == "completed" for r in recs if r.slot == 1 and not _touches(r, 1))
