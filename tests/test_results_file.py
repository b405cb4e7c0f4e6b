"""benchmarks/_results.py: a script rewrites only its own section of RESULTS.md."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results():
    spec = importlib.util.spec_from_file_location("_results", ROOT / "benchmarks" / "_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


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
