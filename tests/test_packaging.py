"""A built wheel holds all three top-level packages, the bundled data and the console script."""
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_wheel_contains_the_three_packages_and_data(tmp_path):
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True, timeout=300)
    wheel = next(tmp_path.glob("splitinfer-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for package in ("splitinfer", "devices", "planner"):
        assert f"{package}/__init__.py" in names, package
    assert "splitinfer/data/lenet_digits.pt" in names
    assert "splitinfer/data/digits_heldout.npz" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "splitinfer = splitinfer.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_importing_the_core_stays_light():
    """The core must not pull in the runtime, Zenoh or stable-baselines3."""
    code = ("import sys, splitinfer, splitinfer.core.costs, splitinfer.core.plan, splitinfer.core.latency, splitinfer.core.config;"
            "bad = [m for m in ('zenoh', 'stable_baselines3', 'sb3_contrib', 'devices', 'gymnasium', 'torchvision')"
            " if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
