"""A UAV's parts on their own: the ready-ordered queue, the real clock, the radio's pacing and the
memory check, each against hand-worked values (no swarm, no Zenoh, nothing timed)."""
from __future__ import annotations

import threading
import time

import pytest

from devices.clock import RealClock
from devices.queues import ReadyQueue, Transfer
from devices.uav import Uav
from splitinfer.core.config import DEVICE_KINDS, ChannelConfig, GridConfig
from splitinfer.core.messages import decode_msg
from splitinfer.core.wire import FrameHeader


# --- ReadyQueue -------------------------------------------------------------------------------

def test_ready_queue_serves_by_readiness_then_arrival():
    q = ReadyQueue()
    for t, item in ((3.0, "c"), (1.0, "a1"), (2.0, "b"), (1.0, "a2"), (float("-inf"), "warm-up"), (1.0, "a3")):
        q.put(t, item)
    assert [q.get() for _ in range(6)] == ["warm-up", "a1", "a2", "a3", "b", "c"]


def test_ready_queue_get_waits_for_a_put_and_close_releases_a_waiter():
    q = ReadyQueue()
    got: list = []
    waiting = threading.Thread(target=lambda: got.append(q.get()))
    waiting.start()
    q.put(5.0, "x")
    waiting.join(10)
    assert got == ["x"]
    waiting = threading.Thread(target=lambda: got.append(q.get()))
    waiting.start()
    q.close()
    waiting.join(10)
    assert got == ["x", None] and not waiting.is_alive()


# --- RealClock --------------------------------------------------------------------------------

def test_real_clock_never_returns_before_the_deadline():
    clock = RealClock()
    for dt in (0.0001, 0.001, 0.01):  # within the spin stretch, around it, and slept
        target = time.time() + dt
        clock.wait_until(target)
        assert time.time() >= target


def test_real_clock_finish_waits_for_an_early_stage_and_reports_a_late_one():
    clock = RealClock()
    due = time.time() + 0.005
    assert clock.finish(due) == (due, False)
    assert time.time() >= due
    past = time.time() - 1.0
    end, late = clock.finish(past)
    assert late is True and end >= past + 1.0  # the timeline slips to the real time


def test_real_clock_arrival_is_the_senders_end_never_later_than_now():
    clock = RealClock()
    past = time.time() - 5.0
    assert clock.arrival(past) == past
    future = time.time() + 100.0
    assert clock.arrival(future) <= time.time()


# --- the radio --------------------------------------------------------------------------------

class StepClock:
    """A real-clock stand-in: waiting moves time forward at once; ``lag`` is how late the thread wakes."""

    virtual = False
    paced = True
    dilation = 1.0

    def __init__(self, lag: float = 0.0) -> None:
        self.t = 0.0
        self.lag = lag

    def begin(self, modeled_start: float) -> float:
        return modeled_start

    def host_s(self, wall_s: float) -> float:
        return wall_s

    def wait_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def now(self) -> float:
        return self.t + self.lag


class Recorder:
    def __init__(self, clock: StepClock) -> None:
        self.clock = clock
        self.chunks: list[tuple[float, FrameHeader, bytes]] = []
        self.up: list[dict] = []

    def send_chunk(self, dest, header, payload) -> None:
        self.chunks.append((self.clock.t, FrameHeader.from_bytes(header), bytes(payload)))

    def send_ctl(self, dest, message, payload=None) -> None:
        pass

    def send_up(self, message, payload=None) -> None:
        self.up.append(decode_msg(message))


def _uav(clock, rate_bps: float = 20e6):
    transport = Recorder(clock)
    uav = Uav(0, DEVICE_KINDS["rpi-560"], transport)
    uav.clock, uav.receiver.run, uav.radio.rates = clock, "r", {1: rate_bps}
    return uav, transport


def _frame(n_floats: int, request: int = 7) -> tuple[FrameHeader, bytes]:
    n = 4 * n_floats
    header = FrameHeader(run="r", request=request, source=0, route=(0, 1), layer=1, dtype="float32",
                         shape=(n_floats,), length=n, sender=0, dest=1, capture_t=0.0)
    return header, (bytes(range(256)) * (n // 256 + 1))[:n]


def test_radio_paces_a_long_frame_chunk_by_chunk_at_the_link_rate():
    # 20 Mbit/s: 4 ms of airtime is 10 000 bytes, so a 1 MB activation goes out as 100 chunks,
    # chunk k released when the link has carried its last byte: 2.0 s + 4 ms * (k + 1)
    uav, sent = _uav(StepClock())
    header, data = _frame(250_000)
    uav.radio.send(Transfer(header, data, 2.0, []))
    assert len(sent.chunks) == 100
    assert b"".join(p for _, _, p in sent.chunks) == data
    for k, (t, h, payload) in enumerate(sent.chunks):
        assert (h.offset, len(payload)) == (10_000 * k, 10_000)
        assert t == pytest.approx(2.0 + 0.004 * (k + 1), abs=1e-9)
    last = sent.chunks[-1][1]
    hop = last.hops[-1]
    assert last.ready_t == pytest.approx(2.4) and last.sent_bytes == 1_000_000
    assert (hop["start"], hop["end"], hop["late"]) == (2.0, pytest.approx(2.4), False)
    assert (uav.counters.bytes_sent, uav.counters.frames_sent, uav.counters.late_transfers) == (1_000_000, 1, 0)


def test_radio_serves_transfers_in_turn_a_second_one_waits_for_the_first():
    uav, sent = _uav(StepClock())
    for request, ready in ((1, 0.0), (2, 0.1)):  # 400 KB = 160 ms at 20 Mbit/s; the second waits
        header, data = _frame(100_000, request)
        uav.radio.send(Transfer(header, data, ready, []))
    ends = {h.request: h.hops[-1] for _, h, _ in sent.chunks if h.hops}
    assert (ends[1]["start"], ends[1]["end"]) == (0.0, pytest.approx(0.16))
    assert (ends[2]["start"], ends[2]["end"]) == (pytest.approx(0.16), pytest.approx(0.32))


def test_a_radio_that_wakes_late_counts_the_transfer_late_and_records_when_it_left():
    uav, sent = _uav(StepClock(lag=0.01))  # the host schedules the radio 10 ms late
    header, data = _frame(2_500)  # 10 KB: 4 ms of airtime
    uav.radio.send(Transfer(header, data, 0.0, []))
    hop = sent.chunks[-1][1].hops[-1]
    assert hop["late"] is True and uav.counters.late_transfers == 1
    assert hop["left"] == pytest.approx(0.014) and hop["end"] == pytest.approx(0.004)


# --- memory ---------------------------------------------------------------------------------

@pytest.mark.parametrize("mode, uses, ok, need", [
    ("resident", [1, 1, 2], True, 700),  # layer 1 once, however many requests run it
    ("per_request", [1, 2], True, 700),
    ("per_request", [1, 1, 2], False, 1300),  # eq. 8a as written: a copy per request
])
def test_a_worker_counts_memory_the_way_the_scenario_reads_it(monkeypatch, mode, uses, ok, need):
    import torch

    import splitinfer.core.split_net

    uav, sent = _uav(StepClock())
    uav.memory_bytes = 1000
    uav.radio.channel, uav.radio.grid = ChannelConfig().channel(), GridConfig().grid()
    uav.layers.param_bytes, uav.layers.memory_mode = {1: 600, 2: 100}, mode
    uav.layers.specs, uav.layers.net, uav.layers.seed, uav.layers.state = {1: None, 2: None}, "lenet", 0, None
    monkeypatch.setattr(splitinfer.core.split_net, "build_unit", lambda *a: torch.nn.Linear(1, 1))  # 8 bytes of tensors
    monkeypatch.setattr(uav.compute, "warm_up", lambda units: None)
    uav.enter_slot({"slot": 0, "positions": {"0": 0, "1": 1}, "hold": sorted(set(uses)), "uses": uses})
    (reply,) = sent.up
    assert (reply["ok"], reply["weight_bytes"]) == (ok, need)
    assert sorted(uav.layers.units) == ([1, 2] if ok else [])


def test_a_second_copy_of_a_rerouted_stage_is_dropped_a_stage_on_another_route_runs():
    """After a reroute the sender (still holding the frame) and its next hop (which had queued it)
    may both send it on to the new UAV: that UAV runs the first copy only. The stand-in holds no
    layers, so a stage that runs says so in a ``failed`` message."""
    from devices.queues import Job

    uav, transport = _uav(StepClock())
    header, data = _frame(4)
    rerouted = header.chunk(0, route=(0, 0), layer=0)
    uav.compute.run_job(Job(rerouted, data, 1, 0.0, []))
    uav.compute.run_job(Job(rerouted, data, 1, 0.0, []))  # the other copy
    assert [m["type"] for m in transport.up] == ["failed"] and uav.counters.duplicate_jobs == 1
    uav.compute.run_job(Job(header.chunk(0, route=(0, 0, 0), layer=0), data, 1, 0.0, []))  # another route: runs
    assert [m["type"] for m in transport.up] == ["failed", "failed"]
