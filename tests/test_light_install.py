"""``pip install splitinfer`` without extras runs ``launch`` and ``worker``.

A fresh virtual environment (no system site-packages) gets exactly the distributions the core
``dependencies`` of pyproject.toml resolve to, linked from this installation
(:mod:`benchmarks.light_env`), and the checkout: stable-baselines3, sb3-contrib, gymnasium,
highspy, matplotlib and scikit-learn cannot be imported there. In it, ``splitinfer launch
--uavs 5`` (the default scenario, AlexNet with the bundled PPO policy, two slots) completes with
every decision equal to the unsplit model's, and a ``splitinfer worker`` joins a coordinator
(``launch --external``) and serves its requests; a command that needs an extra says which in
one line.
"""
from __future__ import annotations

import json
import os
import subprocess

import pytest

from conftest import ROOT

LAB = ("stable_baselines3", "sb3_contrib", "gymnasium", "highspy", "matplotlib", "sklearn")


@pytest.fixture(scope="module")
def light(tmp_path_factory):
    from benchmarks.light_env import build

    python = build(tmp_path_factory.mktemp("light"))
    return python, python.parent / "splitinfer"


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["SPLITINFER_SECRET"] = "light-install-test-secret-0123456789"
    return env


def test_the_lab_libraries_cannot_be_imported_but_the_runtime_can(light):
    python, _ = light
    for module in LAB:
        proc = subprocess.run([str(python), "-c", f"import {module}"], capture_output=True, text=True, env=_env())
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, module
    proc = subprocess.run([str(python), "-c", "import sys, torch, zenoh, splitinfer, devices.worker, "
                           "splitinfer.runtime.coordinator; print(sys.prefix)"],
                          capture_output=True, text=True, env=_env(), cwd="/")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(python.parent.parent)


def test_launch_with_the_default_planner_runs_in_the_light_install(light):
    _, splitinfer = light
    proc = subprocess.run([str(splitinfer), "launch", "--uavs", "5", "--slots", "2", "--json"],
                          capture_output=True, text=True, env=_env(), cwd="/", timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout)
    assert s["planner"] == "ppo" and s["completed"] == s["requests"] == 8
    assert s["matches_reference"] == s["completed"]


def test_a_worker_joins_a_coordinator_in_the_light_install(light):
    from devices.zconf import free_tcp_port

    _, splitinfer = light
    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    coord = subprocess.Popen([str(splitinfer), "launch", "--external", "--uavs", "2", "--net", "lenet",
                              "--requests", "8", "--slots", "2", "--listen", hub, "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd="/")
    worker = subprocess.Popen([str(splitinfer), "worker", "--uav-id", "0", "--uav-id", "1", "--device", "rpi-560", "--device", "rpi-512",
                               "--connect", hub], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=_env(), cwd="/")
    try:
        out, err = coord.communicate(timeout=180)
        w_out, w_err = worker.communicate(timeout=60)
    finally:
        for p in (coord, worker):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert coord.returncode == 0, err[-3000:]
    s = json.loads(out)
    assert s["completed"] == 8 and s["matches_reference"] == 8
    assert worker.returncode == 0, w_err[-2000:]
    assert "joined swarm" in w_err


def test_a_command_that_needs_an_extra_names_it_in_one_line(light):
    _, splitinfer = light
    for args, extra in ((["train", "--net", "lenet"], "train"),
                        (["plan", "--net", "lenet", "--planners", "static", "--runs", "1"], "solver"),
                        (["bench", "--net", "lenet"], "figures")):
        proc = subprocess.run([str(splitinfer), *args], capture_output=True, text=True, env=_env(), cwd="/",
                              timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert f"pip install 'splitinfer[{extra}]'" in proc.stderr


def test_readme_installs_what_the_tests_need():
    """The test command installs '.[test]', which pulls every extra (tests/test_pins.py holds the pins)."""
    text = (ROOT / "README.md").read_text()
    assert "pip install -e '.[test]' && python -m pytest -q" in text
    assert "pip install -e . && splitinfer launch --uavs 5" in text
