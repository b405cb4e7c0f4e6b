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
