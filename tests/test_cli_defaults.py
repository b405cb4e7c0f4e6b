"""The CLI's defaults: one table behind every command, help that shows defaults and loads nothing heavy."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]


def run_cli(*args, timeout=180, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "splitinfer", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


def test_top_level_help_and_version_do_not_import_torch():
    code = ("import sys\nfrom splitinfer.cli import main\n"
            "for argv in (['--help'], ['--version']):\n"
            "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
            "heavy = sorted(m for m in ('torch', 'zenoh', 'stable_baselines3', 'planner', 'devices') if m in sys.modules)\n"
            "print('HEAVY', heavy, file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert "HEAVY []" in out.stderr, out.stderr
    assert "launch" in out.stdout and "splitinfer 0.1.0" in out.stdout


def test_subcommand_help_shows_defaults():
    out = run_cli("train", "--help")
    assert out.returncode == 0, out.stderr
    text = " ".join(out.stdout.split())
    for flag, default in (("--steps", "(default: "), ("--lr", "(default: 0.00025)"), ("--net", "(default: alexnet)"),
                          ("--eval-episodes", "(default: ")):
        assert flag in text
        assert default in text.split(flag, 2)[-1][:400], (flag, default)


def test_scenario_json_is_the_config_launch_runs(tmp_path):
    """The same flags give the same settings and derived values in ``scenario --json`` and ``launch --out``."""
    flags = ["--uavs", "3", "--net", "lenet", "--slots", "2", "--seed", "3"]
    shown = run_cli("scenario", *flags, "--json")
    assert shown.returncode == 0, shown.stderr
    preview = json.loads(shown.stdout)
    assert preview["requests"] == 8 and preview["slot_s"] == 0.01  # the table: 4 a slot, LeNet's slot
    out = tmp_path / "runs" / "run.json"
    ran = run_cli("launch", *flags, "--record", str(out), "--json", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr[-2000:]
    config = json.loads(out.read_text())["config"]
    derived = preview.pop("derived")
    assert config["scenario"] == preview
    assert config["derived"] == derived
    assert config["planner"] == derived["planner"] and config["hot_cells"] == derived["hot_cells"]
    summary = json.loads(ran.stdout)  # --json: the summary, nothing else, on stdout
    assert summary["requests"] == 8 and summary["completed"] == 8


def test_every_command_defaults_to_the_same_net():
    for command in ("scenario", "plan", "train"):
        from splitinfer.cli import build_parser

        args = build_parser(load={command}).parse_args([command])
        assert args.net is None  # resolved by splitinfer.core.defaults, one DEFAULT_NET for all


def test_the_defaults_table_has_a_row_for_every_net_and_no_other():
    from splitinfer.core.defaults import DEFAULT_NET, NET_DEFAULTS
    from splitinfer.core.netnames import NET_NAMES

    assert set(NET_DEFAULTS) == set(NET_NAMES) and DEFAULT_NET in NET_DEFAULTS


def test_every_subcommand_help_is_quick_to_build():
    """No subcommand's parser loads torch: ``splitinfer COMMAND --help`` answers at once too."""
    code = ("import sys\nfrom splitinfer.cli import build_parser\nbuild_parser()\n"
            "print('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.stdout.strip() == "False", out.stderr
