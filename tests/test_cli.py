"""The command line as users meet it: JSON shape, tables, and one-line errors for bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from splitinfer.cli import COMMANDS, build_parser


ROOT = Path(__file__).parents[1]


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "splitinfer", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_profile_json_has_exactly_the_documented_shape():
    out = run_cli("profile", "--net", "alexnet", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"net", "input_shape", "layers", "total_mults", "total_weight_bytes"}
    assert data["net"] == "alexnet" and data["input_shape"] == [3, 227, 227]
    assert [l["index"] for l in data["layers"]] == list(range(1, 9))
    for layer in data["layers"]:
        assert set(layer) == {"index", "name", "mults", "weight_bytes", "out_bytes", "out_shape"}
        assert all(isinstance(layer[k], int) for k in ("index", "mults", "weight_bytes", "out_bytes"))
    assert data["total_mults"] == 716_767_232 == sum(l["mults"] for l in data["layers"])
    assert data["total_weight_bytes"] == 4 * 61_100_840


def test_profile_table_lists_every_layer_and_totals():
    out = run_cli("profile", "--net", "lenet")
    assert out.returncode == 0
    for name in ("conv1", "conv2", "fc1", "fc2", "fc3", "651,720", "248,024"):
        assert name in out.stdout


@pytest.mark.parametrize("args, message", [
    (("profile", "--net", "resnet"), "invalid choice: 'resnet'"),
    (("scenario", "--weights", "/no/such/file.pt"), "weights file not found"),
    (("scenario", "--set", "channel.bandwidth_hz=-1"), "bandwidth_hz must be positive"),
    (("scenario", "--set", "channel.bandwith_hz=5"), "unknown setting 'channel.bandwith_hz'"),
    (("scenario", "--uavs", "30"), "do not fit a 5x5 grid"),
    (("scenario", "--grid", "5by5"), "--grid takes ROWSxCOLS"),
    (("scenario", "--hot-cells", "6"), "6 hot cells need at least 6 UAVs"),
    (("scenario", "--config", "/no/such.toml"), "config file not found"),
    (("scenario", "--devices", "rpi-999"), "unknown device kind 'rpi-999'"),
    (("nonsense",), "invalid choice: 'nonsense'"),
    (("scenario", "--cell-m", "1e12"), "the channel gives 0 bit/s across the grid"),
    (("scenario", "--set", "channel.noise_w=1e300"), "the channel gives 0 bit/s across the grid"),
    (("scenario", "--slot-s", "inf"), "slot_s positive and finite"),
    (("scenario", "--rate", "nan"), "--rate must be >= 0"),
    (("plan", "--runs", "1", "--planners", "greedy", "--record", "/no/such/dir/x.json"), "--record: cannot write"),
    (("launch", "--uavs", "3", "--net", "lenet", "--record", "/no/such/dir/x.json"), "--record: cannot write"),
    # a folder that looks writable to root but is not: refused before the run, not after it
    (("launch", "--uavs", "3", "--net", "lenet", "--record", "/proc/x.json"), "--record: cannot write /proc/x.json"),
    (("train", "--net", "lenet", "--steps", "10", "--out", "/proc/x"), "--out: cannot create /proc/x/"),
    (("train", "--method", "dagger", "--net", "lenet", "--out", "/proc/x"), "--out: cannot create /proc/x/"),
    (("launch", "--uavs", "5", "--net", "alexnet", "--policy", "planner/policies/ppo-lenet-5uav.npz"),
     "was trained for another scenario: net 'lenet' (scenario has 'alexnet')"),
    (("launch", "--uavs", "3", "--net", "lenet", "--grid", "3x3", "--planner", "imitation"),
     "no bundled imitation policy fits this scenario (imitation-lenet-any.npz: rows 3 outside the trained 4-12"),
    (("launch", "--uavs", "3", "--planner", "greedy", "--policy", "x.npz"), "--policy is for --planner ppo or a2c"),
    (("launch", "--time-dilation", "0"), "--time-dilation takes auto or a factor >= 1, got '0'"),  # before the policy's line
    (("launch", "--images", "/no/such/folder"), "--images: not a folder: /no/such/folder"),
    (("launch", "--uavs", "3", "--planner", "optimal"), "'optimal' was a heuristic and is now called 'search'"),
    (("plan", "--planners", "greedy,optimal"), "'optimal' was a heuristic and is now called 'search'"),
    (("plan", "--net", "alexnet", "--uavs", "51", "--grid", "8x8", "--planners", "greedy,imitation"),
     "uavs 51 outside the trained 3-50"),
    (("plan", "--net", "vgg16", "--uavs", "8", "--grid", "7x7", "--planners", "greedy,a2c"),
     "no bundled a2c policy fits this scenario (no any-swarm a2c policy a2c-vgg16-any.npz is bundled)"),
    (("plan", "--net", "vgg16", "--uavs", "8", "--grid", "7x7", "--slot-s", "30", "--planners", "greedy,imitation"),
     "no bundled imitation policy fits this scenario (imitation-vgg16-any.npz: slot_s 60.0 (scenario has 30.0))"),
    (("plan", "--net", "lenet", "--uavs", "5", "--grid", "7x7", "--planners", "greedy,a2c"),  # says which file and why
     "(a2c-lenet-5uav.npz was trained for grid [5, 5, 20.0] (scenario has [7, 7, 20.0]) and no any-swarm"),
    (("train", "--method", "dagger", "--rounds", "-1"), "--rounds must be >= 0, --round-slots and --ppo-chunk >= 1"),
    (("train", "--method", "dagger", "--planner", "a2c"), "--method dagger trains masked ppo policies"),
    (("train", "--method", "dagger", "--start", "/no/such.npz"), "policy file not found: /no/such.npz"),
    (("train", "--method", "dagger", "--net", "lenet", "--uavs", "4"),
     "--method dagger needs a start policy trained for this scenario (imitation-lenet-any.npz is an any-swarm policy)"),
])
def test_bad_input_is_one_line_on_stderr_and_nonzero(args, message):
    out = run_cli(*args)
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert message in lines[0]
    assert "Traceback" not in out.stderr


def test_toml_config_and_set_layering(tmp_path):
    cfg = tmp_path / "swarm.toml"
    cfg.write_text('net = "alexnet"\nuavs = 4\n[channel]\nbandwidth_hz = 5e6\n')
    out = run_cli("scenario", "--config", str(cfg), "--set", "uavs=3", "--json")
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert (s["net"], s["uavs"], s["channel"]["bandwidth_hz"]) == ("alexnet", 3, 5e6)
    bad = tmp_path / "bad.toml"
    bad.write_text("net = \n")
    out = run_cli("scenario", "--config", str(bad))
    assert out.returncode == 2 and "not valid TOML" in out.stderr


def test_every_command_is_documented_in_the_readme():
    from pathlib import Path

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    parser = build_parser()
    registered = parser._subparsers._group_actions[0].choices
    for name in registered:
        assert f"splitinfer {name}" in readme, f"README does not show 'splitinfer {name}'"
    assert set(registered) <= set(COMMANDS)


def test_plan_json_stays_parseable_when_the_milp_solver_runs():
    """HiGHS prints a banner on fd 1 at its first construction; --json output must not carry it."""
    out = run_cli("plan", "--net", "lenet", "--uavs", "3", "--runs", "1", "--planners", "static,greedy", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert [r["planner"] for r in data["results"]] == ["static", "greedy"]
