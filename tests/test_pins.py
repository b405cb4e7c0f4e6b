"""The version pins in pyproject.toml agree with what is installed and with each other.

- ``pip check``: the installed set is consistent;
- every pin holds the installed (tested) version;
- where we pin two distributions and the installed one requires the other, our floor of the
  other meets that requirement's lower bound (stable-baselines3 2.9 needs torch 2.8: our torch
  floor may not be below it), except for the packages released in lockstep with one partner,
  whose pairing at our floors is checked from their published metadata instead;
- the extras: ``[test]`` pulls every other extra, and the core holds none of the lab's libraries.
"""
from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, distribution

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from conftest import ROOT

PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
#: what the floors' own releases require, from their published METADATA (Requires-Dist):
#: (distribution, its version at our floor) -> requirements on other distributions we pin
AT_FLOORS = {
    ("torchvision", "0.23.0"): ["torch==2.8.0", "numpy"],
    ("stable-baselines3", "2.4.0"): ["gymnasium<1.1.0,>=0.29.1", "numpy<2.0,>=1.20", "torch>=1.13", "matplotlib"],
    ("sb3-contrib", "2.4.0"): ["stable-baselines3<3.0,>=2.4.0"],
}
#: released in lockstep with one partner: their current release needs the partner's current one
LOCKSTEP = {"torchvision", "sb3-contrib"}
#: the lab's libraries, none of which a UAV host installs
LAB = {"stable-baselines3", "sb3-contrib", "gymnasium", "highspy", "matplotlib", "scikit-learn"}


def _pins() -> dict[str, Requirement]:
    reqs = [Requirement(r) for r in PROJECT["dependencies"]]
    for extra in PROJECT["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return {canonicalize_name(r.name): r for r in reqs if canonicalize_name(r.name) != "splitinfer"}


def _floor(req: Requirement) -> Version | None:
    lows = [Version(s.version) for s in req.specifier if s.operator in (">=", "==", "~=")]
    return max(lows) if lows else None


def test_pip_check_passes():
    proc = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_pin_holds_the_installed_version():
    for name, req in _pins().items():
        try:
            installed = distribution(name).version
        except PackageNotFoundError:
            raise AssertionError(f"{name} is pinned but not installed: install '.[test]'") from None
        assert req.specifier.contains(installed, prereleases=True), f"{req} does not hold the tested {name} {installed}"
        floor = _floor(req)
        assert floor is None or floor <= Version(installed), req


def test_our_floors_meet_what_the_installed_packages_require_of_each_other():
    pins = _pins()
    for name in pins:
        if name in LOCKSTEP:
            continue
        for text in distribution(name).requires or []:
            req = Requirement(text)
            other = canonicalize_name(req.name)
            if other not in pins or (req.marker is not None and not req.marker.evaluate({"extra": ""})):
                continue
            needed, ours = _floor(req), _floor(pins[other])
            assert needed is None or (ours is not None and ours >= needed), \
                f"{name} {distribution(name).version} needs {req}; our floor is {pins[other]}"


def test_the_releases_at_our_floors_accept_our_other_floors():
    pins = _pins()
    for (name, at), needs in AT_FLOORS.items():
        assert _floor(pins[name]) == Version(at), f"the table is for {name} {at}; our pin is {pins[name]}"
        for text in needs:
            req = Requirement(text)
            ours = _floor(pins[canonicalize_name(req.name)])
            if ours is not None:
                assert req.specifier.contains(ours), f"{name} {at} needs {req}; our floor is {ours}"
    # gymnasium 1.x is supported by stable-baselines3 from 2.4 on
    if _floor(pins["gymnasium"]) >= Version("1.0"):
        assert _floor(pins["stable-baselines3"]) >= Version("2.4")


def test_the_core_is_light_and_the_test_extra_pulls_every_other():
    core = {canonicalize_name(Requirement(r).name) for r in PROJECT["dependencies"]}
    assert not core & LAB
    extras = PROJECT["optional-dependencies"]
    pulled = set()
    for text in extras["test"]:
        req = Requirement(text)
        if canonicalize_name(req.name) == "splitinfer":
            pulled |= req.extras
    if "all" in pulled:
        pulled |= {e for r in extras["all"] for e in Requirement(r).extras}
    assert pulled >= set(extras) - {"test", "all"}
    assert {canonicalize_name(Requirement(r).name) for e in ("train", "solver", "figures") for r in extras[e]} >= LAB
