"""The processing worker's fit batches: while the pool is busy the bursts after the one in
flight wait and go together (at most ``fit_batch`` per call), in order, and every burst's result
is the one it gets fitted alone; ``fit_batch=1`` sends each burst alone; a run aborted with bursts
still waiting for a batch publishes them as ``skipped: stopped``."""

from __future__ import annotations

import concurrent.futures as cf
import threading
import time

import numpy as np
import pytest

from angvel.instrument.acquire.bus import FullPolicy, ResultsBus
from angvel.instrument.acquire.results import REASON_STOPPED, FitTask, LiveResult, fit_task
from angvel.instrument.acquire.ring import RingBuffer
from angvel.instrument.acquire.worker import ProcessingSettings, ProcessingWorker
from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.analysis import analyze_burst
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import PRESETS
from angvel.instrument.sim.stream import FlowStream

pytestmark = pytest.mark.usefixtures("no_leaked_threads_or_processes")

N_SAMPLES = 400_000


class GatedExecutor(cf.Executor):
    """One thread that runs the calls in order; the first waits for ``gate``, so the bursts
    detected meanwhile pile up. Records how many bursts each call carried."""

    def __init__(self) -> None:
        self._pool = cf.ThreadPoolExecutor(1)
        self.gate = threading.Event()
        self.sizes: list[int] = []
        self._first = True

    def submit(self, fn, /, *args, **kwargs):
        task = args[0]
        assert isinstance(task, FitTask)
        self.sizes.append(len(task.bursts))
        gate = self._first
        self._first = False

        def call():
            if gate:
                self.gate.wait(30.0)
            return fn(*args, **kwargs)

        return self._pool.submit(call)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self.gate.set()
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def run_worker(paper_scene, detector, executor, settings, *, abort_after_bursts: int | None = None) -> list[LiveResult]:
    """Stream 400 000 samples of the paper flow through a worker on ``executor``; open the gate
    once the detector has seen them all (so bursts pile up behind the first call), or abort the
    run once ``abort_after_bursts`` bursts were detected, gate still closed."""
    x = FlowStream(paper_scene, np.random.default_rng(21)).read(N_SAMPLES)
    ring = RingBuffer(1 << 20)
    bus = ResultsBus()
    sub = bus.subscribe("test", 1 << 14, FullPolicy.BLOCK)
    worker = ProcessingWorker(ring, bus, detector, PRESETS["fast"], FeatureSchema(8), settings=settings,
                              executor=executor)
    worker.start()
    for a in range(0, x.size, 4096):
        ring.write(x[a:a + 4096])
    ring.close()
    deadline = time.monotonic() + 30.0
    if abort_after_bursts is None:
        while worker.stats.samples < x.size and time.monotonic() < deadline:
            time.sleep(0.01)
        assert worker.stats.samples == x.size, "the detector did not see the whole stream in 30 s"
        executor.gate.set()
    else:
        while worker.stats.bursts < abort_after_bursts and time.monotonic() < deadline:
            time.sleep(0.001)
        assert worker.stats.bursts >= abort_after_bursts, "too few bursts detected in 30 s"
        worker.abort()
    assert worker.finish(30.0)
    executor.shutdown()
    return [m for m in sub.drain() if isinstance(m, LiveResult)]


def test_a_busy_pool_gets_batches_in_order_with_the_results_of_single_fits(paper_scene, paper_detector_settings):
    ex = GatedExecutor()
    settings = ProcessingSettings(fit_workers=1, fit_batch=5, max_queued_bursts=1024, max_pending=2048)
    live = run_worker(paper_scene, paper_detector_settings, ex, settings)
    fitted = [r for r in live if not r.skip_reason and r.burst.ok]
    assert len(fitted) >= 20
    assert [r.sequence for r in live] == list(range(len(live)))
    # two calls per fit process may be in flight: the first two went alone; while the first
    # waited, the rest came in calls of up to 5
    assert ex.sizes[:2] == [1, 1] and max(ex.sizes) == 5 and sum(ex.sizes) == len(fitted)
    assert all(1 <= s <= 5 for s in ex.sizes)
    fs = paper_detector_settings.fs
    for r in fitted:
        alone = analyze_burst(r.burst, fs, FeatureSchema(8), PRESETS["fast"], paper_detector_settings.tail_seed)
        assert alone.accepted == r.analysis.accepted
        if alone.accepted:
            assert np.array_equal(alone.features, r.analysis.features)


def test_fit_batch_one_sends_each_burst_alone(paper_scene, paper_detector_settings):
    ex = GatedExecutor()
    settings = ProcessingSettings(fit_workers=1, fit_batch=1, max_queued_bursts=1024, max_pending=2048)
    live = run_worker(paper_scene, paper_detector_settings, ex, settings)
    assert set(ex.sizes) == {1} and len(ex.sizes) == sum(not r.skip_reason and r.burst.ok for r in live)


def test_bursts_still_waiting_for_a_batch_when_the_run_is_aborted_are_skipped_stopped(
    paper_scene, paper_detector_settings
):
    ex = GatedExecutor()  # never opened before the abort: every fit but the first waits
    settings = ProcessingSettings(fit_workers=1, fit_batch=4, max_queued_bursts=1024, max_pending=2048)
    live = run_worker(paper_scene, paper_detector_settings, ex, settings, abort_after_bursts=10)
    assert [r.sequence for r in live] == list(range(len(live)))
    assert all(r.accepted is False or not r.skip_reason for r in live)
    stopped = [r for r in live if r.skip_reason == REASON_STOPPED]
    assert stopped, "the aborted run published no skipped: stopped result"
    assert all(not r.accepted for r in stopped)


def test_fit_task_fits_every_burst_it_carries(paper_scene, paper_detector_settings):
    from angvel.instrument.signal.detector import detect_bursts

    x = FlowStream(paper_scene, np.random.default_rng(22)).read(200_000)
    bursts = [b for b in detect_bursts(x, paper_detector_settings) if b.ok][:3]
    assert len(bursts) == 3
    fs = paper_detector_settings.fs
    task = FitTask(tuple(bursts), fs, FeatureSchema(8), PRESETS["fast"], 7)
    out = fit_task(task)
    assert [r.burst for r in out] == bursts
    for b, r in zip(bursts, out):
        alone = analyze_burst(b, fs, FeatureSchema(8), PRESETS["fast"], 7)
        assert (alone.features is None) == (r.features is None)
        if r.features is not None:
            assert np.array_equal(alone.features, r.features)


@pytest.mark.parametrize("bad", [0, -1])
def test_fit_batch_below_one_is_refused(bad):
    with pytest.raises(ParameterError, match="fit_batch"):
        ProcessingSettings(fit_batch=bad)
