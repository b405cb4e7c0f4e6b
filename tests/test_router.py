"""A star network: the swarm through one Zenoh router, members that reach only the hub.

- ``splitinfer hub`` (its own process) relays a loopback swarm whose coordinator and workers
  connect to it alone (``launch --hub``);
- across network namespaces (``--hosts netns --router``, the coordinator's session is the
  router) no UAV namespace can reach another's address, not even with a route added by hand,
  only the hub's; the run completes with every decision bitwise equal to the unsplit model's,
  the bytes each sender counted equal to those its receiver counted, and the fidelity
  (measured/predicted latency) of the same run without the router. The same probe finds every
  UAV reachable from every other in the mesh, so it can fail.

The namespace tests need root and iproute2 (CI runs as root); elsewhere they are skipped.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import threading

import pytest

from conftest import ROOT, exact_across_namespaces, needs_root_with

needs_root = needs_root_with("ip", "tc", reason="network namespaces need root and iproute2 (ip, tc); CI runs as root")
SECRET = "router-test-secret-0123456789abcdef"


def _env() -> dict:
    return {**os.environ, "SPLITINFER_SECRET": SECRET, "PYTHONPATH": str(ROOT)}


# --- without namespaces ---------------------------------------------------------------------------

def test_a_star_member_connects_to_the_hub_alone_and_listens_nowhere():
    from devices.workerconf import UavSpec, WorkerConfig
    from splitinfer.cli import build_parser
    from splitinfer.cli.worker_cmd import config_from_args

    conf = WorkerConfig((UavSpec(0, "rpi-560"),), ("tcp/10.0.0.5:7447",), listen=(), mode="client")
    argv = conf.argv()
    assert argv[argv.index("--hub") + 1] == "tcp/10.0.0.5:7447" and "--listen" not in argv and "--connect" not in argv
    assert WorkerConfig.from_json(conf.to_json()).mode == "client"
    args = build_parser(load={"worker"}).parse_args(["worker", *argv])
    os.environ.setdefault("SPLITINFER_SECRET", SECRET)
    parsed = config_from_args(args)
    assert parsed.mode == "client" and parsed.listen == () and parsed.connect == ("tcp/10.0.0.5:7447",)


def test_star_options_that_cannot_hold_are_refused_in_one_line():
    from splitinfer.core.config import resolve_scenario
    from splitinfer.core.errors import UserError
    from splitinfer.runtime.coordinator import LaunchConfig
    from splitinfer.runtime.hosts import HostsConfig
    from splitinfer.runtime.prechecks import check_hosts

    s = resolve_scenario("default", overrides={"net": "lenet", "uavs": 3})
    for conf, words in ((LaunchConfig(s, hub="tcp/127.0.0.1:7447", router=True), "not both"),
                        (LaunchConfig(s, hub="tcp/127.0.0.1:7447", listen="tcp/127.0.0.1:7448"), "listens nowhere"),
                        (LaunchConfig(s, hub="tcp/127.0.0.1:7447", hosts=HostsConfig(hosts="netns")), "--router"),
                        (LaunchConfig(s, router=True, hosts=HostsConfig(hosts="netns", radio="tc")), "every link")):
        with pytest.raises(UserError, match=words) as err:
            check_hosts(conf)
        assert "\n" not in str(err.value)
    proc = subprocess.run([sys.executable, "-m", "splitinfer", "worker", "--uav-id", "0", "--device", "rpi-560",
                           "--hub", "tcp/127.0.0.1:7447", "--listen", "tcp/127.0.0.1:0"],
                          capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "listens nowhere" in proc.stderr


def test_splitinfer_hub_relays_a_swarm_whose_members_connect_to_it_alone():
    import json

    from devices.zconf import free_tcp_port

    hub_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    hub = subprocess.Popen([sys.executable, "-m", "splitinfer", "hub", "--listen", hub_ep],
                           stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
    try:
        assert "Zenoh router on" in hub.stderr.readline()
        proc = subprocess.run([sys.executable, "-m", "splitinfer", "launch", "--net", "lenet", "--uavs", "3",
                               "--requests", "8", "--slots", "2", "--hub", hub_ep, "--json"],
                              capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=180)
        assert proc.returncode == 0, proc.stderr[-3000:]
        s = json.loads(proc.stdout)
        assert s["completed"] == 8 and s["matches_reference"] == 8
        assert s["shared_bytes_sent"] == s["shared_bytes_received"] == s["shared_bytes_predicted"] > 0
        assert s["hosts"]["star"] is True
        # without the swarm's secret the hub refuses the link: a stranger cannot join through it
        other = {**_env(), "SPLITINFER_SECRET": "not-the-swarm-secret-000000000"}
        stranger = subprocess.run([sys.executable, "-m", "splitinfer", "worker", "--uav-id", "0", "--device",
                                   "rpi-560", "--hub", hub_ep, "--join-timeout", "3"],
                                  capture_output=True, text=True, env=other, cwd=ROOT, timeout=60)
        assert stranger.returncode != 0 and "joined swarm" not in stranger.stderr
    finally:
        hub.terminate()
        hub.wait(10)
    assert hub.returncode == 0


# --- across namespaces ----------------------------------------------------------------------------

_CONNECT = ("import socket, sys\ntry:\n    socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=2.5)\n"
            "    print('reached')\nexcept OSError as exc:\n    print('unreachable', exc)\n")
_LISTEN = ("import socket, sys, time\ns = socket.socket()\ns.bind((sys.argv[1], 9911))\ns.listen()\n"
           "print('up', flush=True)\ntime.sleep(30)\n")


def _reaches(ns: str, host: str, port: int) -> bool:
    out = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", _CONNECT, host, str(port)],
                         capture_output=True, text=True, timeout=30).stdout
    return out.startswith("reached")


def probe(hub: str) -> dict:
    """From inside this process's UAV namespaces: UAV 0's routes, whether it reaches UAV 1 (a
    listener there) plainly and with a route added by hand, and whether it reaches the hub."""
    ns = sorted(n for n in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
                if n.startswith(f"splitinfer-{os.getpid()}-"))
    ns = sorted(ns, key=lambda n: int(n.rsplit("-u", 1)[1]))
    addr = [re.search(r"inet (\S+?)/", subprocess.run(["ip", "-n", n, "-4", "-o", "addr", "show", "dev", "eth0"],
                                                     capture_output=True, text=True).stdout).group(1) for n in ns]
    host, port = hub.split("/", 1)[1].rsplit(":", 1)
    out = {"routes": subprocess.run(["ip", "-n", ns[0], "route"], capture_output=True, text=True).stdout.split("\n")}
    listener = subprocess.Popen(["ip", "netns", "exec", ns[1], sys.executable, "-c", _LISTEN, addr[1]],
                                stdout=subprocess.PIPE, text=True)
    try:
        assert listener.stdout.readline().strip() == "up"
        out["to_uav"] = _reaches(ns[0], addr[1], 9911)
        added = subprocess.run(["ip", "-n", ns[0], "route", "add", f"{addr[1]}/32", "dev", "eth0"],
                               capture_output=True).returncode == 0
        out["to_uav_with_route"] = _reaches(ns[0], addr[1], 9911)
        if added:
            subprocess.run(["ip", "-n", ns[0], "route", "del", f"{addr[1]}/32", "dev", "eth0"], capture_output=True)
        out["to_hub"] = _reaches(ns[0], host, int(port))
    finally:
        listener.kill()
        listener.wait()
    return out


class Prober:
    """Hooks that probe the namespaces while the workers start (they exist from then on)."""

    def __init__(self) -> None:
        from splitinfer.runtime.hooks import Hooks

        self.found: dict = {}
        self.thread: threading.Thread | None = None
        prober = self

        class _Hooks(Hooks):
            def phase(self, text: str) -> None:
                m = re.search(r"waiting for \d+ UAV workers on (\S+)", text)
                if m and prober.thread is None:
                    prober.thread = threading.Thread(target=lambda: prober.found.update(probe(m.group(1))))
                    prober.thread.start()

        self.hooks = _Hooks()


def _run(router: bool):
    from splitinfer.core.config import resolve_scenario
    from splitinfer.runtime.coordinator import LaunchConfig, run_launch
    from splitinfer.runtime.hosts import HostsConfig

    scenario = resolve_scenario("default", overrides={"net": "lenet", "uavs": 3, "requests": 12, "slots": 2,
                                                      "slot_s": 0.02, "seed": 3})
    prober = Prober()
    result = run_launch(LaunchConfig(scenario, planner="random", join_timeout_s=180.0, router=router,
                                     hosts=HostsConfig(hosts="netns")), prober.hooks)
    prober.thread.join(60)
    return result, prober.found


@pytest.fixture(scope="module")
def mesh_and_star():
    return _run(router=False), _run(router=True)


@needs_root
def test_in_the_star_no_uav_namespace_reaches_another_only_the_hub(mesh_and_star):
    (_, mesh), (_, star) = mesh_and_star
    assert mesh["to_uav"] and mesh["to_hub"]  # the probe sees reachability where there is some
    hub_route = [r for r in star["routes"] if r.strip()]
    assert len(hub_route) == 1 and hub_route[0].split()[1:3] == ["dev", "eth0"]  # one route: to the hub
    assert not star["to_uav"] and not star["to_uav_with_route"]  # the bridge's ports are isolated
    assert star["to_hub"]


@needs_root
def test_a_star_across_namespaces_completes_exactly_with_the_fidelity_of_the_mesh(mesh_and_star):
    from splitinfer.runtime.netns import leftovers

    (mesh, _), (star, _) = mesh_and_star
    s, h = star.summary, star.summary["hosts"]
    exact_across_namespaces(star, 12)
    assert h["star"]
    # every shared byte went up a UAV's link to the router and down another's
    assert h["uplink_bytes"] >= s["shared_bytes_sent"] > 0 and h["downlink_bytes"] >= s["shared_bytes_received"]
    m = mesh.summary
    assert m["completed"] == 12 and m["shared_bytes_sent"] == s["shared_bytes_sent"]
    assert abs(s["median_ratio"] - m["median_ratio"]) <= 0.05, (s["median_ratio"], m["median_ratio"])
    assert 0.95 <= s["median_ratio"] <= 1.10
    assert leftovers(h["tag"]) == [] and leftovers(m["hosts"]["tag"]) == []
