"""benchmarks/_results.py: a script rewrites only its own section of RESULTS.md."""
from __future__ import annotations

import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results():
    return importlib.import_module("benchmarks._results")


def test_update_section_rewrites_only_its_section(results, tmp_path):
    path = tmp_path / "RESULTS.md"
    results.update_section("alpha", "first alpha\n", command="python a.py", path=path)
    results.update_section("beta", "only beta\n", command="python b.py", path=path)
    before = path.read_text()
    beta = before[before.index("<!-- BEGIN beta -->"):before.index("<!-- END beta -->")]
    results.update_section("alpha", "second alpha\n", command="python a.py --again", path=path)
    after = path.read_text()
    assert "second alpha" in after and "first alpha" not in after
    assert after.count("<!-- BEGIN alpha -->") == 1 and after.count("<!-- END alpha -->") == 1
    assert beta in after  # the other script's section, byte for byte
    assert after.index("BEGIN alpha") < after.index("BEGIN beta")  # kept in place
    assert "python a.py --again" in after and "cores" in after  # stamped: command and machine
    assert after.startswith("# Benchmark results")


def test_markdown_with_backslashes_and_bad_names(results, tmp_path):
    path = tmp_path / "RESULTS.md"
    results.update_section("x", "a \\1 b \\g<0>\n", command="c", path=path)
    results.update_section("x", "a \\1 b \\g<0> again\n", command="c", path=path)
    assert "a \\1 b \\g<0> again" in path.read_text()
    with pytest.raises(ValueError):
        results.update_section("bad name -->", "x", path=path)


def test_a_section_is_stamped_with_the_load_its_measuring_run_sampled(results, tmp_path, monkeypatch):
    loads = iter([(0.3, 0.5, 0.5), (1.7, 0.7, 0.5), (0.5, 0.6, 0.5)])
    monkeypatch.setattr(results.os, "getloadavg", lambda: next(loads, (0.5, 0.6, 0.5)))
    m = results.Measurement(command="python bench.py --quick", every_s=0.01)
    deadline = results.time.monotonic() + 5
    while len(m.loads) < 2 and results.time.monotonic() < deadline:
        results.time.sleep(0.01)
    rec = m.stop()
    assert rec["load_1min"] == [0.3, 1.7] and rec["command"] == "python bench.py --quick"
    path = tmp_path / "RESULTS.md"
    results.update_section("x", "figures\n", command="python bench.py --from run.json", path=path, measured=[rec])
    text = path.read_text()
    assert "load average (1 min) 0.3-1.7 while it ran, 0.6 (5 min) at its end" in text
    assert "by `python bench.py --quick`" in text and "python bench.py --from run.json" in text
    assert f"UTC, on {results.machine()}, load average" in text  # the measuring host, in its record


def test_a_record_rendered_on_another_host_names_the_host_it_was_measured_on(results, tmp_path):
    rec = {"command": "python bench.py", "start": 1_800_000_000.0, "end": 1_800_000_060.0,
           "machine": "2 cores, 24 GiB, Some Other CPU; Python 3.11.7", "load_1min": [0.2, 0.4], "load_5min_end": 0.3}
    path = tmp_path / "RESULTS.md"
    results.update_section("x", "figures\n", command="python bench.py --from run.json", path=path, measured=[rec])
    assert "UTC, on 2 cores, 24 GiB, Some Other CPU; Python 3.11.7, load average" in path.read_text()
    older = {k: v for k, v in rec.items() if k != "machine"}  # a record from before machines were kept
    results.update_section("x", "figures\n", path=path, measured=[older])
    assert "Some Other CPU" not in path.read_text()


@pytest.mark.parametrize("script, flag", [("hop_overhead", "--from"), ("pipelining", "--from")])
def test_from_renders_the_load_the_measuring_run_recorded_and_refuses_a_file_without(script, flag, tmp_path):
    import json
    import subprocess
    import sys

    rec = {"command": "python -m benchmarks.x --out run.json", "start": 1_800_000_000.0, "end": 1_800_000_120.0,
           "load_1min": [0.3, 0.9], "load_5min_end": 0.6}
    if script == "hop_overhead":
        row = {"net": "alexnet", "bytes": 618348, "runtime_s": 1e-3, "wire_s": 8e-4, "zenoh_s": 3e-4,
               "zenoh_rtt_s": 4e-4, "hops": 5, "mac_s": 1e-4, "hmac_s": 7e-4, "in_process_s": 5e-5, "before_s": None}
        saved = {"runs": [{"net": "alexnet", "completed": 3, "matches_reference": 3}], "before": {}, "before_ref": None,
                 "ladder": [row]}
    else:
        run = {"per_s": 50.0, "completed": 8, "requests": 8, "uavs_computing": 5, "layers_at_once": 3.0,
               "hops_per_request": 2}
        saved = {"requests": 8, "repeats": 1, "layer_times": [0.002] * 8, "unsplit": 34.0, "pair": 68.0,
                 "swarms": {"static planner's plan": [run]}}
    for name, data in (("old.json", saved), ("run.json", {**saved, "measured": rec})):
        (tmp_path / name).write_text(json.dumps(data))
    out = subprocess.run([sys.executable, "-m", f"benchmarks.{script}", flag, str(tmp_path / "run.json"),
                          "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "load average (1 min) 0.3-0.9 while it ran, 0.6 (5 min) at its end" in out.stdout
    assert "by `python -m benchmarks.x --out run.json`" in out.stdout
    old = subprocess.run([sys.executable, "-m", f"benchmarks.{script}", flag, str(tmp_path / "old.json"),
                          "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert old.returncode != 0 and "no record of its measuring run" in old.stderr and "Traceback" not in old.stderr


def _ladder_row(nbytes: int, added_ms: float) -> dict:
    raw = 4e-4
    return {"net": "vgg16", "bytes": nbytes, "runtime_s": raw + added_ms / 1e3, "wire_s": 5e-4, "zenoh_s": 1e-4,
            "zenoh_idle_s": raw, "zenoh_rtt_s": 2e-4, "hops": 9, "mac_s": 1e-4, "hmac_s": 1e-3, "in_process_s": 1e-5,
            "before_s": None}


def test_hop_verdict_states_the_1_mib_target_and_every_size_near_it(tmp_path):
    """The 1 MiB figure is interpolated from the measured sizes around it, and a miss just above
    1 MB is shown beside it, never hidden by it."""
    import json
    import subprocess
    import sys

    rec = {"command": "python -m benchmarks.hop_overhead --out run.json", "start": 1_800_000_000.0,
           "end": 1_800_000_120.0, "load_1min": [0.1, 0.2], "load_5min_end": 0.1}
    ladder = [_ladder_row(618_348, 0.6), _ladder_row(802_816, 0.75), _ladder_row(1_605_632, 1.05),
              _ladder_row(3_211_264, 1.3)]
    saved = {"runs": [{"net": "vgg16", "completed": 3, "matches_reference": 3}], "before": {}, "before_ref": None,
             "ladder": ladder, "measured": rec}
    (tmp_path / "run.json").write_text(json.dumps(saved))
    out = subprocess.run([sys.executable, "-m", "benchmarks.hop_overhead", "--from",
                          str(tmp_path / "run.json"), "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    # 0.75 + (1.05 - 0.75) * (1048576 - 802816) / (1605632 - 802816) = 0.842
    assert "the runtime adds **+0.84 ms** a hop: within the 1 ms target" in out.stdout
    assert "2 of 3 within 1 ms; the most added **1.05 ms** (vgg16 1,605,632 B" in out.stdout
    ladder[2] = _ladder_row(1_605_632, 1.6)  # 0.75 + 0.85 * 0.306 = 1.01: over at 1 MiB too
    (tmp_path / "run.json").write_text(json.dumps({**saved, "ladder": ladder}))
    out = subprocess.run([sys.executable, "-m", "benchmarks.hop_overhead", "--from",
                          str(tmp_path / "run.json"), "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert "the runtime adds **+1.01 ms** a hop: over the 1 ms target" in out.stdout


def test_pipelining_from_several_files_pools_their_rounds(tmp_path):
    import json
    import subprocess
    import sys

    def saved(ratios: list[float], start: float, requests: int = 240) -> dict:
        rows = [{"per_s": 80.0, "ratio": r, "completed": requests, "requests": requests, "uavs_computing": 2,
                 "layers_at_once": 1.7, "hops_per_request": 2, "middle_per_s": 85.0} for r in ratios]
        return {"requests": requests, "repeats": len(ratios), "layer_times": [0.002] * 8, "unsplit": 50.0,
                "unsplit_runs": [50.0] * (2 * len(ratios)), "pair": 90.0, "pair_ratio": 1.8,
                "pair_runs": [{"per_s": 90.0, "ratio": 1.8}] * len(ratios), "swarms": {"2-stage": rows},
                "measured": {"command": "python -m benchmarks.pipelining --out x.json", "start": start,
                             "end": start + 60, "load_1min": [0.1, 0.2], "load_5min_end": 0.1}}

    (tmp_path / "a.json").write_text(json.dumps(saved([1.40, 1.45, 1.50], 1_800_000_000.0)))
    (tmp_path / "b.json").write_text(json.dumps(saved([1.60, 1.70], 1_800_003_600.0)))
    out = subprocess.run([sys.executable, "-m", "benchmarks.pipelining", "--from", f"{tmp_path / 'a.json'},{tmp_path / 'b.json'}",
                          "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "median of 5 runs" in out.stdout
    assert "| 2-stage | 80.0 | **1.50x** (1.40-1.70) |" in out.stdout  # the median over both files' rounds
    assert out.stdout.count("_Measured ") == 2  # each file's measuring run stamped
    (tmp_path / "c.json").write_text(json.dumps(saved([1.6], 1_800_007_200.0, requests=60)))
    bad = subprocess.run([sys.executable, "-m", "benchmarks.pipelining", "--from", f"{tmp_path / 'a.json'},{tmp_path / 'c.json'}",
                          "--no-results"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode != 0 and "different --requests" in bad.stderr and "Traceback" not in bad.stderr


def test_a_section_names_its_benchmark_as_a_module_whatever_path_ran_it(results, tmp_path, monkeypatch):
    import sys

    monkeypatch.setattr(sys, "argv", [str(ROOT / "benchmarks" / "peak_fidelity.py"), "--repeats", "3"])
    assert results.invocation() == "python -m benchmarks.peak_fidelity --repeats 3"
    path = tmp_path / "RESULTS.md"
    results.update_section("x", "figures\n", path=path)
    assert "_Command: `python -m benchmarks.peak_fidelity --repeats 3`_" in path.read_text()
    monkeypatch.setattr(sys, "argv", ["/elsewhere/bench.py"])
    assert results.invocation() == "python /elsewhere/bench.py"


def test_a_stamp_names_a_scratch_file_outside_the_tree_by_its_name(results, monkeypatch):
    import sys

    monkeypatch.setattr(sys, "argv", [str(ROOT / "benchmarks" / "hop_overhead.py"), "--from",
                                      f"/scratch/perf/a.json,{ROOT / 'runs' / 'b.json'}", "--out=/scratch/c.json"])
    assert results.invocation() == "python -m benchmarks.hop_overhead --from a.json,runs/b.json --out=c.json"


def test_a_section_is_headed_by_its_name_so_docs_can_link_to_it(results, tmp_path):
    path = tmp_path / "RESULTS.md"
    results.update_section("peak_fidelity", "figures\n", command="python -m benchmarks.peak_fidelity", path=path)
    assert "<!-- BEGIN peak_fidelity -->\n## peak_fidelity\n\n_" in path.read_text()
