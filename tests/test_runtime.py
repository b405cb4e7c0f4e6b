"""The runtime with real processes: worker subprocesses exchanging real activations over Zenoh.

Timing targets live in benchmarks/fidelity.py; these tests check behaviour that could break:
decisions equal to the unsplit model bitwise, every byte counted at both ends, transfers paced
no faster than rho, refusals reported, every request a record, and no process left behind.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, alive, cli, kill_leftovers, stop_all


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


def test_transfers_are_paced_at_the_channel_rate(lenet_swarm_run):
    for r in lenet_swarm_run.records:
        for h in r.hops:
            if h["k"] != "tx":
                continue
            airtime = 8 * h["bytes_sent"] / h["rho_bps"]
            # the receiver stamps when the last byte was there: never before the emulated radio
            # could have sent it, and not absurdly long after (a sanity bound, not a timing target)
            assert h["end"] - h["start"] == pytest.approx(airtime, abs=2e-6)
            assert h["arrived"] - h["start"] >= airtime * 0.999
            assert h["arrived"] - h["start"] < airtime + 5.0


def test_late_transfers_counted_by_workers_are_the_ones_the_records_flag(lenet_swarm_run):
    flagged = sum(bool(h["late"]) for r in lenet_swarm_run.records for h in r.hops if h["k"] == "tx")
    s = lenet_swarm_run.summary
    assert sum(w["late_transfers"] for w in s["workers"].values()) == flagged == s["late_transfers"]


def test_route_follows_the_plan_and_compute_is_throttled(lenet_swarm_run):
    from splitinfer.costs import net_profile
    from splitinfer.latency import segments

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


def test_no_worker_survives_the_run(lenet_swarm_run):
    pids = [w["pid"] for w in lenet_swarm_run.config["workers"].values()]
    assert len(pids) == 3
    assert not [p for p in pids if alive(p)]


@pytest.fixture
def external_workers():
    """Two 'splitinfer worker' processes started by hand; UAV 1 has too little memory for LeNet's fc1."""
    from devices.zconf import free_tcp_port

    port = free_tcp_port()
    hub = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SPLITINFER_SECRET": EXTERNAL_SECRET}
    procs = []
    try:
        for uav, extra in ((0, []), (1, ["--memory-mib", "0.05"])):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "splitinfer", "worker", "--uav-id", str(uav), "--device", "rpi-560",
                 "--connect", hub, "--swarm", "t-ext", *extra],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        yield hub, procs
    finally:
        stop_all(procs)


EXTERNAL_SECRET = "external-workers-test-secret"


def test_external_workers_join_and_the_planner_uses_the_budget_they_report(external_workers):
    """UAV 1 reports 0.05 MiB for weights: no plan gives it more, so nothing is refused or fails."""
    from splitinfer.config import resolve_scenario
    from splitinfer.costs import net_profile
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
    for p in procs:  # the coordinator told the external workers to stop
        assert p.wait(timeout=15) == 0
    for p in procs:  # and each said whom it joined and when its first slot came
        err = p.stderr.read().decode()
        assert f"joined swarm 't-ext': coordinator at {hub}" in err and "first slot (slot 0)" in err, err


def test_launch_cli_runs_writes_json_and_leaves_nothing_running(tmp_path):
    out = tmp_path / "run.json"
    proc = cli("launch", "--net", "lenet", "--uavs", "3", "--requests", "6", "--slots", "2", "--seed", "2",
               "--out", str(out), timeout=180)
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
               "--requests", "4", "--slots", "1", "--out", str(out), timeout=180)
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
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", "3",
                             "--requests", "2000", "--slots", "100", "--slot-s", "1"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    workers: list[int] = []
    try:
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            lines.append(line)
            if "slot 1/" in line or not line:
                break
        assert any("slot 1/" in ln for ln in lines), "".join(lines)[-2000:]
        workers = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                                  text=True).stdout.split()]
        assert len(workers) == 3
        proc.send_signal(sig)
        t0 = time.monotonic()
        proc.wait(timeout=20)
        assert time.monotonic() - t0 < 10
        assert proc.returncode != 0
        time.sleep(0.2)
        assert not [p for p in workers if alive(p)]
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
    from splitinfer.config import resolve_scenario
    from splitinfer.errors import UserError
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch

    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a state dict")
    scenario = resolve_scenario(overrides={"net": "lenet", "uavs": 2, "n_hot_cells": 1, "requests": 2,
                                           "slots": 1, "weights": str(bad)})
    # the worker's own reason, not the coordinator's fallback after its configure deadline
    with pytest.raises(UserError, match="could not load its net: cannot read weights file"):
        run_launch(LaunchConfig(scenario, planner="greedy", swarm="t-badweights"))
