"""Network namespaces as UAV hosts: created, reachable only on their own links, always removed.

These need root (CI runs as root) and iproute2; elsewhere they are skipped with the reason.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, alive, exact_across_namespaces, needs_root_with

needs_root = needs_root_with("ip", "tc", reason="network namespaces need root and iproute2 (ip, tc); CI runs as root")


def test_refuses_in_one_line_without_root(monkeypatch):
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.netns import Namespaces

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    with pytest.raises(UserError, match="needs root") as err:
        Namespaces(3).open()
    assert "\n" not in str(err.value)


def test_options_that_need_namespaces_are_refused_without_them():
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.hosts import HostsConfig

    for conf in (HostsConfig(radio="tc"), HostsConfig(loss=0.1), HostsConfig(jitter_ms=5)):
        with pytest.raises(UserError, match="--hosts netns"):
            conf.check()
    with pytest.raises(UserError, match="real clock"):
        HostsConfig(hosts="netns", radio="tc").check("virtual")
    with pytest.raises(UserError, match="--loss"):
        HostsConfig(hosts="netns", loss=1.5).check()


@needs_root
def test_namespaces_get_private_addresses_and_are_removed_on_close():
    from splitinfer.runtime.netns import Namespaces, leftovers

    with Namespaces(3) as spaces:
        assert spaces.subnet.is_private
        made = leftovers(spaces.tag)
        assert len(made) == 3 + 1 + 3  # namespaces, the bridge, the host ends of the veths
        inside = subprocess.run(["ip", "-n", spaces.ns(1), "-4", "-o", "addr", "show", "dev", "eth0"],
                                capture_output=True, text=True).stdout
        assert f"{spaces.address(1)}/24" in inside
        routes = subprocess.run(["ip", "-n", spaces.ns(1), "route"], capture_output=True, text=True).stdout
        assert "default" not in routes  # nothing sent inside can leave the run's own links
    assert leftovers(spaces.tag) == []


_OWNER = """
import sys, time
from splitinfer.runtime.netns import Namespaces
n = Namespaces(2).open()
print(n.tag, n._reaper.pid, flush=True)
time.sleep(120)
"""


def _owner():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", _OWNER], stdout=subprocess.PIPE, text=True, env=env)
    tag, reaper = p.stdout.readline().split()
    return p, tag, int(reaper)


def _gone_within(tag: str, seconds: float) -> list[str]:
    from splitinfer.runtime.netns import leftovers

    deadline = time.monotonic() + seconds
    while (left := leftovers(tag)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


@needs_root
def test_sigkill_of_the_owner_leaves_nothing():
    from splitinfer.runtime.netns import leftovers

    p, tag, _ = _owner()
    assert len(leftovers(tag)) == 5
    p.kill()
    p.wait()
    assert _gone_within(tag, 10.0) == []


@needs_root
def test_a_later_run_sweeps_what_a_killed_owner_and_reaper_left():
    from splitinfer.runtime.netns import Namespaces, leftovers

    p, tag, reaper = _owner()
    os.kill(reaper, signal.SIGKILL)
    p.kill()
    p.wait()
    time.sleep(0.2)
    assert len(leftovers(tag)) == 5  # nobody cleaned: the reaper died first
    with Namespaces(1) as later:
        assert leftovers(tag) == []
        assert len(leftovers(later.tag)) == 3


# --- swarms across namespaces ---------------------------------------------------------------------

def _run(net: str, overrides: dict, planner: str = "random", **hosts):
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.hosts import HostsConfig

    scenario = resolve_scenario("default", overrides={"net": net, "uavs": 3, **overrides})
    return run_launch(LaunchConfig(scenario, planner=planner, join_timeout_s=180.0,
                                   hosts=HostsConfig(hosts="netns", **hosts)))


@pytest.fixture(scope="module")
def netns_lenet_run():
    """3-UAV LeNet, one namespace per UAV, app pacing; the random planner makes many hops."""
    return _run("lenet", {"requests": 12, "slots": 2, "slot_s": 0.02, "seed": 3})


def _no_trace_of(report: dict) -> None:
    from splitinfer.runtime.netns import leftovers

    assert leftovers(report["tag"]) == []  # namespaces (with their eth0 and its qdiscs), veths, bridge
    netns = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not [ns for ns in report["namespaces"] if ns in netns]
    host = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout
    assert report["subnet"].rsplit(".", 1)[0] + "." not in host
    qdiscs = subprocess.run(["tc", "qdisc", "show"], capture_output=True, text=True).stdout
    assert f"sinf{report['tag']}" not in qdiscs


@needs_root
def test_lenet_swarm_across_namespaces_completes_exactly_and_leaves_nothing(netns_lenet_run):
    result = netns_lenet_run
    s, h = result.summary, result.summary["hosts"]
    exact_across_namespaces(result, 12)
    # every shared byte crossed a kernel link between namespaces (not Zenoh's shared memory);
    # the links carry headers and control on top
    assert h["link_bytes"] >= s["shared_bytes_sent"] > 0
    assert s["paced_s"] > 0  # app radio: the worker paced its chunks
    _no_trace_of(h)


@needs_root
def test_kernel_shaping_holds_a_frame_of_many_chunks_to_its_rate_without_worker_pacing():
    """AlexNet frames (600 kB input, 130-260 kB activations) cross tc-shaped links: each takes at
    least 8K/rho from the sender's first put to the receiver's last byte, and no worker slept to
    pace it (paced_s is the radio's total pacing wait; under app pacing it is > 0)."""
    from devices.radio import CHUNK_AIRTIME_S, MAX_CHUNK, MIN_CHUNK

    result = _run("alexnet", {"requests": 2, "slots": 1, "seed": 1}, radio="tc")
    s = result.summary
    assert s["completed"] == 2, s["failure_reasons"]
    assert all(r.matches_reference for r in result.records)
    txs = [h for r in result.records for h in r.hops if h["k"] == "tx"]
    assert txs and all(h["radio"] == "tc" for h in txs)
    many = []
    for h in txs:
        chunk = int(min(MAX_CHUNK, max(MIN_CHUNK, h["rho_bps"] / 8 * CHUNK_AIRTIME_S)))
        if h["bytes_sent"] >= 8 * chunk:
            many.append(h)
            assert h["arrived"] - h["start"] >= 8 * h["bytes_sent"] / h["rho_bps"], h
    assert many, "no frame of many chunks crossed a link"
    assert s["paced_s"] == 0.0
    assert all(w["paced_s"] == 0.0 for w in s["workers"].values())
    assert s["hosts"]["rate_changes"] >= 6  # every ordered pair of 3 UAVs got its rho
    _no_trace_of(s["hosts"])


@needs_root
def test_lossy_links_drop_packets_in_the_kernel_and_every_request_is_accounted_for():
    result = _run("lenet", {"requests": 8, "slots": 1, "slot_s": 0.02, "seed": 5}, loss=0.05)
    s = result.summary
    assert s["completed"] + s["failed"] == 8 and s["lost"] == 0
    assert all(r.status == "completed" or r.reason for r in result.records)
    assert all(r.matches_reference for r in result.records if r.status == "completed")
    assert s["hosts"]["dropped_packets"] > 0  # the kernel really dropped packets between UAVs
    assert s["drift_p50_s"] is not None and s["hosts"]["label"].endswith("loss 5.0%")
    _no_trace_of(s["hosts"])


@needs_root
def test_jitter_is_a_netem_delay_on_each_uav_port_or_a_one_line_refusal():
    from splitinfer.runtime.netns import Namespaces, NetnsError, leftovers, run_cmd
    from splitinfer.runtime.shaping import LinkShaper

    with Namespaces(2) as spaces:
        try:
            LinkShaper(spaces, False, jitter_ms=4.0).install()
        except NetnsError as exc:  # this kernel has no netem
            assert "netem" in str(exc) and "\n" not in str(exc)
        else:
            port = run_cmd(["tc", "qdisc", "show", "dev", spaces.host_link(1)]).stdout
            assert "netem" in port and "delay 2ms  2ms" in port.replace("2.0ms", "2ms")
    assert leftovers(spaces.tag) == []


@needs_root
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_or_killed_launch_leaves_no_namespace(sig):
    from splitinfer.runtime.netns import leftovers

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", "3",
                             "--requests", "200", "--slots", "50", "--slot-s", "1", "--hosts", "netns"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    tag = f"{proc.pid:x}0"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # until a worker runs inside each of the 3 namespaces
            spaces = [n for n in leftovers(tag) if n.startswith("splitinfer-")]
            pids = [subprocess.run(["ip", "netns", "pids", n], capture_output=True, text=True).stdout.split()
                    for n in spaces]
            if len(spaces) == 3 and all(pids):
                break
            time.sleep(0.2)
        assert len(spaces) == 3 and all(pids)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        assert _gone_within(tag, 15.0) == []
        time.sleep(0.2)
        assert not [p for ps in pids for p in ps if alive(int(p))]  # the workers inside ended too
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_launch_refuses_netns_in_one_line_without_root(monkeypatch, capsys):
    from splitinfer.cli import main

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert main(["launch", "--net", "lenet", "--uavs", "3", "--hosts", "netns"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs root" in err[0]
    assert main(["launch", "--net", "lenet", "--uavs", "3", "--radio", "tc"]) == 2
    assert "--hosts netns" in capsys.readouterr().err
    assert main(["bench", "--net", "lenet", "--uavs", "3", "--hosts", "netns"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs root" in err[0]
