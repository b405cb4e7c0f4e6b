"""Network namespaces as UAV hosts: created, reachable only on their own links, always removed.

These need root (CI runs as root) and iproute2; elsewhere they are skipped with the reason.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT

needs_root = pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("ip") or not shutil.which("tc"),
                                reason="network namespaces need root and iproute2 (ip, tc); CI runs as root")


def test_refuses_in_one_line_without_root(monkeypatch):
    from splitinfer.errors import UserError
    from splitinfer.runtime.netns import Namespaces

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    with pytest.raises(UserError, match="needs root") as err:
        Namespaces(3).open()
    assert "\n" not in str(err.value)


def test_options_that_need_namespaces_are_refused_without_them():
    from splitinfer.errors import UserError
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
