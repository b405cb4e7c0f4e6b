"""Nothing a user runs writes into the package or the checkout unless asked."""
import hashlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]
DATA = ROOT / "splitinfer" / "data"


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_retraining_lenet_writes_a_new_folder_not_the_package(tmp_path):
    before = _digest(DATA)
    out = subprocess.run([sys.executable, "-m", "splitinfer.lenet_training", "--epochs", "1"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    written = list((tmp_path / "runs").glob("lenet-digits-*/lenet_digits.pt"))
    assert len(written) == 1 and (written[0].parent / "digits_heldout.npz").is_file()
    assert _digest(DATA) == before


def test_gitignore_covers_what_the_commands_write_by_default():
    ignored = (ROOT / ".gitignore").read_text().split()
    assert "runs/" in ignored
