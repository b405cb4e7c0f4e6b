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


def test_an_interrupted_training_run_leaves_no_folder(tmp_path):
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "splitinfer", "train", "--net", "lenet", "--steps", "1000000",
                             "--imitation-slots", "0", "--out", str(tmp_path)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    try:
        deadline = time.monotonic() + 240
        while not any(tmp_path.iterdir()) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert any(tmp_path.iterdir()), "the run folder never appeared"
        time.sleep(1.0)  # into PPO
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "removed the unfinished run folder" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
