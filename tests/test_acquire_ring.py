"""The ring buffer: indices, independent cursors, exact overruns, gaps, no torn reads, and a
stalled consumer behind the real serial DAQ on a pseudo-terminal."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from angvel.drivers.daq import create_driver
from angvel.instrument.acquire.errors import StateError
from angvel.instrument.acquire.ring import REASON_OVERRUN, RingBuffer
from angvel.instrument.acquire.source import DaqSettings, DaqSource
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

DEADLINE_S = 30.0  # generous: a loaded 2-core machine


pytestmark = pytest.mark.usefixtures("no_leaked_threads")


def test_indices_survive_wrap_around():
    ring = RingBuffer(10)
    c = ring.consumer("a")
    got = []
    for k in range(7):
        ring.write(np.arange(k * 4, k * 4 + 4, dtype=float), first_index=k * 4)
        r = c.read(100, 1.0)
        assert r.overrun is None and r.first_index == k * 4
        got.append(r.samples)
    assert np.array_equal(np.concatenate(got), np.arange(28.0))
    assert ring.head == 28 and c.cursor == 28 and c.behind == 0


def test_consumers_have_their_own_cursors():
    ring = RingBuffer(100)
    fast, slow = ring.consumer("fast"), ring.consumer("slow")
    ring.write(np.arange(30.0))
    a = fast.read(10, 1.0)
    b = fast.read(100, 1.0)
    s = slow.read(100, 1.0)
    assert (a.first_index, a.stop_index, b.first_index, b.stop_index) == (0, 10, 10, 30)
    assert s.first_index == 0 and np.array_equal(s.samples, np.arange(30.0))
    late = ring.consumer("late")
    assert late.cursor == 30  # sees only what comes after it joined
    assert ring.consumer("from start", start=0).read(5, 1.0).first_index == 0


def test_stalled_consumer_gets_an_overrun_of_the_exact_size():
    ring = RingBuffer(1000)
    stalled = ring.consumer("stalled")
    for k in range(35):
        ring.write(np.arange(k * 100, (k + 1) * 100, dtype=float))
    r = stalled.read(10_000, 1.0)
    assert r.overrun is not None
    assert (r.overrun.start, r.overrun.stop, r.overrun.n_samples) == (0, 2500, 2500)
    assert r.overrun.reason == REASON_OVERRUN
    assert r.first_index == 2500 and np.array_equal(r.samples, np.arange(2500.0, 3500.0))
    assert (stalled.overruns, stalled.lost_samples) == (1, 2500)
    # the next stall is counted again, from where the consumer was
    ring.write(np.arange(3500.0, 5000.0))
    r2 = stalled.read(10_000, 1.0)
    assert (r2.overrun.start, r2.overrun.stop) == (3500, 4000)
    assert (stalled.overruns, stalled.lost_samples) == (2, 3000)


def test_a_write_larger_than_the_ring_keeps_its_tail():
    ring = RingBuffer(8)
    c = ring.consumer("c")
    ring.write(np.arange(20.0))
    r = c.read(100, 1.0)
    assert (r.overrun.start, r.overrun.stop) == (0, 12)
    assert np.array_equal(r.samples, np.arange(12.0, 20.0))


def test_concurrent_reads_are_never_torn_and_losses_tile_exactly():
    """A producer races a consumer over a small ring; every sample handed out must be its own
    index (no torn copy), and returned + lost ranges must tile [0, N) with no gap or overlap."""
    ring = RingBuffer(4096)
    c = ring.consumer("racer")
    n_total = 3_000_000
    block = 977

    def produce():
        i = 0
        while i < n_total:
            m = min(block, n_total - i)
            ring.write(np.arange(i, i + m, dtype=float))
            i += m
        ring.close()

    t = threading.Thread(target=produce)
    t.start()
    out = np.empty(3000)
    spans = []
    lost = 0
    while True:
        r = c.read_into(out, 5.0)
        assert r is not None
        if r.overrun is not None:
            spans.append((r.overrun.start, r.overrun.stop))
            lost += r.overrun.n_samples
        if r.samples.size:
            assert np.shares_memory(r.samples, out)
            assert np.array_equal(r.samples, np.arange(r.first_index, r.stop_index, dtype=float))
            spans.append((r.first_index, r.stop_index))
        if r.end_of_stream:
            break
    t.join(DEADLINE_S)
    pos = 0
    for a, b in spans:
        assert a == pos and b > a
        pos = b
    assert pos == n_total
    assert lost == c.lost_samples


def test_source_gaps_are_nan_and_reported_to_every_consumer():
    ring = RingBuffer(100)
    c = ring.consumer("c")
    ring.write(np.ones(10))
    gap = ring.write_gap(15, "lost by the DAQ: test")
    ring.write(np.ones(5), first_index=15)
    r = c.read(100, 1.0)
    assert (gap.start, gap.stop) == (10, 15)
    assert r.gaps == (gap,)
    assert np.isnan(r.samples[10:15]).all() and np.isfinite(r.samples[:10]).all()
    assert ring.lost_at_source == 5
    with pytest.raises(ParameterError, match="write_gap"):
        ring.write(np.ones(3), first_index=99)


def test_timeouts_end_of_stream_and_closed_ring():
    ring = RingBuffer(16)
    c = ring.consumer("c")
    t0 = time.monotonic()
    assert c.read(4, 0.05) is None
    assert time.monotonic() - t0 >= 0.04
    ring.write(np.arange(3.0))
    ring.close()
    r = c.read(10, 1.0)
    assert r.samples.size == 3 and r.end_of_stream
    r = c.read(10, 1.0)
    assert r.samples.size == 0 and r.end_of_stream
    with pytest.raises(StateError):
        ring.write(np.ones(2))


def test_a_waiting_consumer_wakes_when_data_arrives():
    ring = RingBuffer(16)
    c = ring.consumer("c")
    timer = threading.Timer(0.1, lambda: ring.write(np.ones(4)))
    timer.start()
    r = c.read(16, 10.0)
    timer.join()
    assert r is not None and r.samples.size == 4


def test_the_buffer_is_allocated_once():
    ring = RingBuffer(64)
    buf = ring._buf
    c = ring.consumer("c")
    out = np.empty(32)
    for _ in range(20):
        ring.write(np.ones(13))
        r = c.read_into(out, 1.0)
        assert np.shares_memory(r.samples, out)
    assert ring._buf is buf


def test_arrival_times_follow_the_writes():
    ring = RingBuffer(100, arrival_slots=4)
    for k in range(6):
        ring.write(np.ones(10), arrival=100.0 + k)
    assert ring.arrival_time(59) == 105.0
    assert ring.arrival_time(40) == 104.0
    assert ring.arrival_time(60) is None  # not written yet
    assert ring.arrival_time(5) is None  # older than the table remembers


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: RingBuffer(0), "capacity"),
        (lambda: RingBuffer(10).write(np.ones((2, 2))), "1-D"),
        (lambda: RingBuffer(10).consumer("x", start=5), "outside"),
        (lambda: RingBuffer(10).consumer("x").read(0, 1.0), "max_samples"),
        (lambda: RingBuffer(10).consumer("x").read(1, 0.0), "timeout_s"),
        (lambda: RingBuffer(10).consumer("x").read_into(np.empty(4, np.float32), 1.0), "float64"),
    ],
)
def test_bad_input_is_refused(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_stalled_consumer_behind_the_serial_daq_loses_an_exact_range():
    """The simulated serial DAQ (pty, pyserial, the real driver) fills a small ring while one
    consumer does not read: its next read reports the lost range, and the samples after it
    are bit for bit the device's stream at those indices — so the range is exactly right."""
    seed = 5
    ring = RingBuffer(1 << 15)
    stalled = ring.consumer("stalled")
    driver = create_driver("sim-serial", seed=seed, paced=False, frame_samples=1024)
    source = DaqSource(driver, ring, DaqSettings(100_000.0, 10.0, 0), max_samples=400_000)
    source.open()
    source.start()
    try:
        assert source.join(DEADLINE_S), "the DAQ did not deliver 400 000 samples in time"
    finally:
        source.stop()
    assert source.error is None
    r = stalled.read(1 << 20, 1.0)
    head = ring.head
    assert head == 400_000
    assert r.overrun is not None and r.overrun.start == 0
    assert r.overrun.stop == head - ring.capacity == r.first_index
    assert (stalled.overruns, stalled.lost_samples) == (1, head - ring.capacity)
    assert r.samples.size == ring.capacity and r.end_of_stream
    flow = FlowStream(load_scene("paper").with_fs(100_000.0), np.random.default_rng(seed))
    expected = flow.read(head).astype(np.float32).astype(np.float64)
    assert np.array_equal(r.samples, expected[r.first_index :])


def test_gaps_and_arrivals_stay_bounded_over_a_long_run():
    ring = RingBuffer(1000, arrival_slots=16, max_gaps=8)
    c = ring.consumer("reader")
    for k in range(5000):  # a run with a source gap every other write
        ring.write(np.ones(3))
        ring.write_gap(ring.head + 2, "device counter jumped")
        r = c.read(100, 0.1)
        assert r is not None and len(r.gaps) == 1 and r.gaps[0].stop == ring.head  # the gap just written
    assert len(ring._gaps) == 8 and ring._arrival_stop.size == 16
    assert ring.lost_at_source == 2 * 5000


def test_a_block_reader_waits_for_min_samples_but_never_past_its_timeout():
    """``min_samples``: the read waits (on the ring's condition, not a loop) until that many
    are there, returns what there is at the timeout, None if nothing came, and the end of the
    stream as always."""
    ring = RingBuffer(1000)
    c = ring.consumer("block")
    ring.write(np.arange(10.0), first_index=0)

    def later() -> None:
        time.sleep(0.2)
        ring.write(np.arange(10.0, 300.0), first_index=10)

    t = threading.Thread(target=later)
    t.start()
    t0 = time.monotonic()
    r = c.read(1000, 5.0, min_samples=200)
    waited = time.monotonic() - t0
    t.join()
    assert r.first_index == 0 and np.array_equal(r.samples, np.arange(300.0)) and waited < 4.0
    ring.write(np.arange(300.0, 305.0), first_index=300)
    t0 = time.monotonic()
    r = c.read(1000, 0.2, min_samples=500)  # at the timeout: what there is
    assert np.array_equal(r.samples, np.arange(300.0, 305.0)) and time.monotonic() - t0 >= 0.19
    assert c.read(1000, 0.05, min_samples=500) is None  # nothing new at all
    out = np.empty(64)
    ring.write(np.arange(305.0, 400.0), first_index=305)
    r = c.read_into(out, 1.0, min_samples=1000)  # min_samples above max: a full buffer is enough
    assert r.stop_index == 369 and np.array_equal(r.samples, np.arange(305.0, 369.0))
    ring.close()
    assert c.read(1000, 1.0, min_samples=1000).samples.size == 31
    assert c.read(1000, 1.0, min_samples=1000).end_of_stream
    with pytest.raises(ParameterError, match="min_samples"):
        c.read(10, 1.0, min_samples=0)
