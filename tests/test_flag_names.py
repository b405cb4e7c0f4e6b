"""One meaning per flag: --out DIR a folder, --record FILE.json a run's record, --loadgen-scenario
LoadGen's scenario, calibrate --device-file FILE.toml; the old spellings still work, with one
line on stderr saying what they are now."""
from __future__ import annotations

import json

from conftest import cli


def test_plans_old_out_writes_the_record_and_says_it_is_now_record(tmp_path):
    out = tmp_path / "plan.json"
    r = cli("plan", "--net", "lenet", "--uavs", "3", "--runs", "1", "--planners", "greedy", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["results"][0]["planner"] == "greedy"
    notice = [line for line in r.stderr.splitlines() if "is now" in line]
    assert notice == ["splitinfer plan: --out is now --record (--out names a folder, as in bench and train); "
                      "the old spelling works for now"]


def test_old_spellings_of_bench_and_calibrate_mean_the_new_flags(tmp_path):
    r = cli("bench", "--net", "lenet", "--scenario", "offline", "--rate", "3", "--out", str(tmp_path))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 2, r.stderr
    assert "--scenario is now --loadgen-scenario" in lines[0]
    assert "not offline's" in lines[1]  # the value reached --loadgen-scenario
    r = cli("calibrate", "--nets", "lenet", "--out", "/no/such/dir/kind.toml")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 2, r.stderr
    assert "--out is now --device-file" in lines[0] and "--device-file: cannot write" in lines[1]


def test_help_shows_only_the_new_spellings():
    for command, new, old in (("launch", "--record", "--out"), ("plan", "--record", "--out"),
                              ("bench", "--loadgen-scenario", "--scenario "), ("calibrate", "--device-file", "--out")):
        text = cli(command, "--help").stdout
        assert new in text and old not in text.replace(new, ""), command
