"""What a person reads on stderr: one plain line per event, no raw Zenoh log lines."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_a_worker_that_finds_no_coordinator_says_so_in_one_plain_line():
    from devices.zconf import free_tcp_port

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"  # nobody listens here
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SPLITINFER_SECRET": "a-test-secret-of-enough-length"}
    env.pop("RUST_LOG", None)
    out = subprocess.run([sys.executable, "-m", "splitinfer", "worker", "--uav-id", "0", "--device", "rpi-560",
                          "--connect", hub, "--join-timeout", "1"], capture_output=True, text=True, timeout=120,
                         env=env, cwd=ROOT)
    assert out.returncode == 3
    lines = out.stderr.strip().splitlines()
    assert lines == [f"[uav 0] no coordinator answered at {hub} within 1 s"], out.stderr
    assert "\x1b" not in out.stderr and "WARN" not in out.stderr


def test_progress_prints_one_line_per_uav_event_and_no_empty_column():
    import io

    from rich.console import Console

    from splitinfer.runtime.progress import RichProgress

    p = RichProgress(2, 4, ["rpi-560", "rpi-256"])
    p.console = Console(file=io.StringIO(), width=100)  # not a terminal: plain lines
    p.worker(0, "alive")  # liveliness token
    p.worker(0, "alive", "pid 7 on vm")  # hello
    assert [c.header for c in p._render().columns][-1] == "detail"
    p.worker(0, "ready")
    text = p.console.file.getvalue()
    assert text.count("UAV 0") == 1 and "UAV 0: alive pid 7 on vm" in text
    assert [c.header for c in p._render().columns][-1] == "received"  # no detail anywhere: no column for it
