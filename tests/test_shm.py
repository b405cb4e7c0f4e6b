"""The shared-memory pool large payloads are put from (devices.shm), over real Zenoh sessions."""
from __future__ import annotations

import os
import queue
import time

import pytest

from devices.cleanup import own_segments
from devices.memory import one_malloc_arena
from devices.shm import MAX_POOL, MIN_POOL, POOL_FRAMES, ShmPool, pool_bytes
from devices.zconf import SHM_THRESHOLD, free_tcp_port, open_session


def test_pool_size_holds_a_few_of_the_largest_frames_within_bounds():
    assert pool_bytes(1000) == MIN_POOL
    assert pool_bytes(618_348) == 3 << 20 and pool_bytes(618_348) >= POOL_FRAMES * 618_348
    assert pool_bytes(100 << 20) == MAX_POOL


def test_small_payloads_and_a_pool_with_shared_memory_off_put_the_bytes_themselves():
    big = os.urandom(SHM_THRESHOLD)
    small = b"x" * (SHM_THRESHOLD - 1)
    assert ShmPool().payload(small) is small  # not copied anywhere
    off = ShmPool(enabled=False)
    off.reserve(1 << 20)
    assert off.payload(big) is big and off.size == 0


def test_a_pool_whose_buffers_are_all_held_puts_the_bytes_and_counts_it():
    import zenoh

    pool = ShmPool()
    pool.reserve(1 << 20)
    held = []
    for _ in range(POOL_FRAMES * 4):
        out = pool.payload(os.urandom(1 << 20))
        if not isinstance(out, zenoh.shm.ZShmMut):
            break
        held.append(out)
    assert POOL_FRAMES - 1 <= len(held) < POOL_FRAMES * 4 and pool.fallbacks == 1
    assert isinstance(out, bytes) and len(out) == 1 << 20
    held.clear()  # dropped: the pool collects them at its next allocation
    assert isinstance(pool.payload(os.urandom(1 << 20)), zenoh.shm.ZShmMut)


@pytest.mark.parametrize("receiver_shm", [True, False], ids=["shm", "tcp"])
def test_a_pooled_payload_arrives_whole_through_shared_memory_or_copied_onto_a_tcp_link(receiver_shm):
    """Sender and receiver are real sessions; a receiver with shared memory off (as on another
    host) gets the same bytes over TCP."""
    import zenoh

    hub = f"tcp/127.0.0.1:{free_tcp_port()}"
    got: queue.Queue = queue.Queue()
    with open_session([hub], lease_s=None) as tx, open_session(connect=[hub], lease_s=None,
                                                               shared_memory=receiver_shm) as rx:
        sub = rx.declare_subscriber("t/shm", lambda s: got.put((s.payload.to_bytes(), s.payload.as_shm() is not None)))
        pub = tx.declare_publisher("t/shm", congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        before = own_segments()  # the sessions' own segments
        pool = ShmPool()
        pool.reserve(700_000)
        data = os.urandom(618_348)
        out = pool.payload(data)
        assert isinstance(out, zenoh.shm.ZShmMut)
        segments = own_segments() - before
        pub.put(out)
        payload, via_shm = got.get(timeout=10)
        assert payload == data and via_shm == receiver_shm
        assert any(s.endswith(".zenoh") for s in segments)  # the pool's own segment: what devices.cleanup removes
        sub.undeclare()


def test_one_malloc_arena_is_set_on_glibc():
    assert one_malloc_arena()


#: a layer and its frame, as a worker computes and sends them: page faults per round after a warm-up
_FAULTS = r"""
import resource
import torch
torch.set_num_threads(1)
conv, x = torch.nn.Conv2d(64, 128, 3, padding=1), torch.randn(1, 64, 56, 56)
def faults(rounds):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    with torch.inference_mode():
        for _ in range(rounds):
            frame = conv(x).numpy().tobytes()  # a 1.6 MB output and its serialised frame
            del frame
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / rounds
faults(3)
print(faults(10))
"""


def test_a_workers_malloc_settings_reuse_warm_pages_for_its_layer_outputs_and_frames():
    """With glibc's defaults a 1.6 MB layer output and its frame fault their pages in anew each
    time (a fifth of the layer's time here); in a worker's environment (devices.worker_env.worker_env:
    large buffers from a heap that keeps what was freed) they do not."""
    import subprocess
    import sys

    from devices.worker_env import MALLOC_ENV, worker_env

    def per_round(env: dict) -> float:
        out = subprocess.run([sys.executable, "-c", _FAULTS], capture_output=True, text=True, timeout=120, env=env)
        assert out.returncode == 0, out.stderr
        return float(out.stdout.split()[-1])

    plain = {k: v for k, v in worker_env().items() if k not in MALLOC_ENV}
    default, tuned = per_round(plain), per_round(worker_env())
    if default < 100:
        pytest.skip(f"this C library faults in only {default:.0f} pages a round by default: nothing to compare")
    assert tuned < default / 10, (tuned, default)
