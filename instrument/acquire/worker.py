"""The processing worker: streaming detection in a thread, fits in a pool of processes,
the regressor batched, results published in order on the results bus.

Two threads and a process pool::

    ring ──▶ [detect thread] BurstDetector.push ──▶ pending (bounded, in burst order)
                                 │  submit FitTask ──▶ ProcessPoolExecutor (fit_workers)
    bus ◀── [publish thread] head of pending, when done ──▶ predictor (one batch) ──▶ publish

- Batches: a burst goes to the pool at once while fewer than two calls per fit process are
  in flight; otherwise it waits, with the bursts after it, for the next free place, and they
  go together in one call (at most ``fit_batch`` bursts). The fixed cost of a call — two
  pickles, a pipe round trip, the pool's thread wake-ups — is then shared when the pool is
  busy (at 1 MS/s and 200 bursts/s it cost a fifth of a core per burst per call), while a
  burst on a quiet pool waits for nobody.
- Overload: at most ``max_queued_bursts`` fits are queued (waiting for a batch or in the
  pool) or running. A burst detected while the queue is full is not fitted: its result is
  ``skipped: overload`` and counted; the raw samples are still recorded (the recorder reads
  the ring itself) and can be re-analyzed.
- Falling behind the ring (the detector starved of CPU) is an overrun: the lost range is
  published as :class:`~angvel.instrument.acquire.results.LostSamples` and fed to the detector as
  NaN, so sample indices stay aligned and bursts touching it are rejected with a reason.
- Stopping: when the ring is closed the detector finishes and everything pending is
  published. :meth:`ProcessingWorker.finish` waits at most a deadline; fits not done by then
  are published as ``skipped: stopped``.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace

import numpy as np

from angvel.instrument.acquire.bus import ResultsBus
from angvel.instrument.acquire.errors import SessionError
from angvel.instrument.acquire.results import (
    FLAG_BITS,
    FLAG_PREDICTOR_ERROR,
    REASON_OVERLOAD,
    REASON_STOPPED,
    FitTask,
    LiveResult,
    LostSamples,
    OmegaPredictor,
    attach_estimates,
    fit_task,
    skipped,
)
from angvel.instrument.acquire.ring import RingBuffer, RingConsumer
from angvel.instrument.regress.runcheck import RunCheck, burst_summary
from angvel.instrument.acquire.running import LogHistogram, RecentWindow
from angvel.instrument.acquire.state import FINAL_STATES, RunState, StateMachine
from angvel.instrument.checks import integer, positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.runtime import FLAG_AMBIGUOUS, FLAG_RUN, FLAG_UNLIKE
from angvel.instrument.signal.analysis import BurstResult
from angvel.instrument.signal.detector import Burst, BurstDetector, DetectorSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import FitPreset

log = logging.getLogger(__name__)

#: Most recent latencies kept for the exact "recent" percentiles (a fixed float64 ring).
LATENCY_WINDOW = 4096
#: Range (s) and bin ratio of the whole-run latency histogram: quantiles to ±0.5 %.
LATENCY_RANGE_S = (1e-5, 1e3)
LATENCY_BIN_RATIO = 1.01
#: Distinct rejection/skip reasons counted one by one; further ones are counted together
#: under "other" (a reason may carry an exception's text).
MAX_REASONS = 64
REASON_OTHER = "other"
#: Niceness added to the fit processes (see :func:`_fit_process_init`).
FIT_NICE = 5
#: NaN filler fed to the detector per push when it lost samples (bounds the allocation).
NAN_PIECE = 1 << 16


@dataclass(frozen=True)
class ProcessingSettings:
    """How the worker runs.

    fit_workers: fit processes; max_queued_bursts: fits queued or running before new bursts
    are skipped (overload); fit_batch: most bursts sent to a fit process in one call (see the
    module docstring; 1 sends each burst alone); read_chunk: samples per ring read;
    predict_batch: largest batch handed to the predictor; max_pending: bursts awaiting
    publication (bounds memory; the detect thread waits when it is reached).
    """

    fit_workers: int = 2
    max_queued_bursts: int = 64
    fit_batch: int = 4
    read_chunk: int = 8192
    predict_batch: int = 256
    max_pending: int = 1024

    def __post_init__(self) -> None:
        for name in ("fit_workers", "max_queued_bursts", "fit_batch", "read_chunk", "predict_batch", "max_pending"):
            value = integer(name, getattr(self, name))
            if value < 1:
                raise ParameterError(f"processing {name} must be >= 1, got {value}")
        if self.max_pending < self.max_queued_bursts:
            raise ParameterError(
                f"processing max_pending ({self.max_pending}) must be >= max_queued_bursts ({self.max_queued_bursts})"
            )


def start_fit_pool(workers: int) -> tuple[cf.ProcessPoolExecutor, list[cf.Future]]:
    """A process pool for fits, started with the *spawn* method (never fork a process that
    runs threads), and warm-up tasks that make each worker import the fitter. Returns at once:
    do other work, then :func:`wait_fit_pool`. Raises ParameterError for workers < 1."""
    n = integer("fit workers", workers)
    if n < 1:
        raise ParameterError(f"fit workers must be >= 1, got {workers}")
    pool = cf.ProcessPoolExecutor(
        max_workers=n, mp_context=multiprocessing.get_context("spawn"), initializer=_fit_process_init
    )
    return pool, [pool.submit(_warm_up) for _ in range(2 * n)]


def wait_fit_pool(pool: cf.ProcessPoolExecutor, warm_up: list[cf.Future], timeout_s: float = 120.0) -> None:
    """Wait until the warm-up tasks of :func:`start_fit_pool` are done. Raises SessionError
    (and shuts the pool down) if a worker failed to start or the timeout (s) passed."""
    try:
        for f in warm_up:
            f.result(timeout=timeout_s)
    except BaseException as exc:
        pool.shutdown(wait=True, cancel_futures=True)
        raise SessionError(f"the fit processes did not start: {exc!r}") from exc


def make_fit_pool(workers: int, timeout_s: float = 120.0) -> cf.ProcessPoolExecutor:
    """A started, warmed-up fit pool (:func:`start_fit_pool` + :func:`wait_fit_pool`)."""
    pool, warm = start_fit_pool(workers)
    wait_fit_pool(pool, warm, timeout_s)
    return pool


def _fit_process_init() -> None:
    """Runs once in each fit process.

    - Ignore SIGINT/SIGTERM: Ctrl-C (sent to the whole process group) or a service manager's
      SIGTERM stops the main process, which then shuts the pool down in order.
    - Run at a lower priority (nice +:data:`FIT_NICE`): when the CPUs are contended the
      acquisition, detection and recording threads of the main process come first — a fit
      can wait (and is skipped for overload if it waits too long), a sample cannot.
    - Exit when the main process is gone (killed with SIGKILL, crashed): a thread blocks on
      the parent's sentinel, which becomes ready when the parent dies, so no fit process is
      ever left behind waiting for work.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        os.nice(FIT_NICE)
    except OSError:  # not allowed here: run at the same priority
        pass
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with_parent, args=(parent.sentinel,), name="parent-watch", daemon=True).start()


def _exit_with_parent(sentinel: int) -> None:
    multiprocessing.connection.wait([sentinel])
    os._exit(1)


def _warm_up() -> int:
    """Import what a fit needs (runs in each fit process once)."""
    import angvel.instrument.signal.analysis  # noqa: F401

    return 0


@dataclass
class LatencyStats:
    """Result latencies (s) in fixed memory, however long the run: ``run``, a log-binned
    histogram of every latency of the run (quantiles to ±0.5 %,
    :class:`~angvel.instrument.acquire.running.LogHistogram`), and ``recent``, the last
    ``window`` latencies exactly (a preallocated ring)."""

    window: int = LATENCY_WINDOW
    run: LogHistogram = field(init=False, repr=False)
    recent: RecentWindow = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.run = LogHistogram(*LATENCY_RANGE_S, ratio=LATENCY_BIN_RATIO)
        self.recent = RecentWindow(self.window)

    def __len__(self) -> int:
        return self.run.n

    def add(self, latency_s: float) -> None:
        """Count one latency (s)."""
        self.run.add(latency_s)
        self.recent.add(latency_s)


@dataclass
class ProcessingStats:
    """Counters of the worker (cumulative over the run, in fixed memory).

    samples: samples fed to the detector; bursts: detected; accepted/rejected/skipped:
    published results by status; reasons: count per rejection/skip reason (at most
    :data:`MAX_REASONS` distinct ones, the rest under ``"other"``); overruns and
    lost_samples: the detector fell behind the ring; queued_fits: fits queued or running now;
    predict_errors: batches the predictor failed on; latency: result latencies
    (:class:`LatencyStats`); run_warning: the run-level check's warning (the run does not
    look like the model's scene), or None; tracer_radius_px: the tracers' radius the model
    card's radius probe reads from the run check's window (None without a probe or before
    it has enough bursts).
    """

    samples: int = 0
    bursts: int = 0
    published: int = 0
    accepted: int = 0
    rejected: int = 0
    skipped_overload: int = 0
    skipped_stopped: int = 0
    reasons: Counter = field(default_factory=Counter)
    overruns: int = 0
    lost_samples: int = 0
    queued_fits: int = 0
    predict_errors: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)
    run_warning: str | None = None
    tracer_radius_px: float | None = None

    def latency_percentiles(self, qs: tuple[float, ...] = (50.0, 99.0)) -> tuple[float, ...] | None:
        """Latency percentiles (s, ``qs`` in %) over every result of the run (±0.5 %), or None
        when there are none."""
        return self.latency.run.quantiles([q / 100.0 for q in qs])

    def recent_latency_percentiles(self, qs: tuple[float, ...] = (50.0, 99.0)) -> tuple[float, ...] | None:
        """Exact latency percentiles (s) over the last :data:`LATENCY_WINDOW` results, or None."""
        return self.latency.recent.percentiles(qs)

    def count_reason(self, reason: str) -> None:
        """Count one result not accepted for ``reason`` (a new reason beyond
        :data:`MAX_REASONS` distinct ones is counted as ``"other"``)."""
        if reason not in self.reasons and len(self.reasons) >= MAX_REASONS:
            reason = REASON_OTHER
        self.reasons[reason] += 1


@dataclass
class _Pending:
    """A burst awaiting publication: its result already (rejected, skipped), or its place
    ``index`` in the call ``future`` of the pool (None while it waits for a batch)."""

    sequence: int
    burst: Burst
    future: cf.Future | None = None
    index: int = 0
    result: LiveResult | None = None

    def ready(self) -> bool:
        return self.result is not None or (self.future is not None and self.future.done())


class ProcessingWorker:
    """Detect → fit → (predict) → publish, for one run (see the module docstring).

    ring: where samples come from (a consumer starting at ``start_index`` is attached at
    construction, so nothing written afterwards is missed); bus: where results go;
    detector: settings (fs, thresholds); preset, schema: the fit; predictor: optional Ω
    regressor; executor: a fit pool to use (not shut down here); without one the worker
    makes its own with ``settings.fit_workers`` processes and shuts it down at the end;
    on_result: optional callback (publisher thread) for each published result.
    """

    def __init__(
        self,
        ring: RingBuffer,
        bus: ResultsBus,
        detector: DetectorSettings,
        preset: FitPreset,
        schema: FeatureSchema,
        *,
        predictor: OmegaPredictor | None = None,
        settings: ProcessingSettings | None = None,
        executor: cf.Executor | None = None,
        start_index: int = 0,
        on_result: Callable[[LiveResult], None] | None = None,
    ) -> None:
        self.settings = settings or ProcessingSettings()
        self.detector_settings = detector
        self.preset = preset
        self.schema = schema
        self._feature_names = schema.names
        self.predictor = predictor
        self.fs = detector.fs
        self.bus = bus
        self.ring = ring
        self._consumer: RingConsumer = ring.consumer("processing", start=start_index)
        self._executor = executor
        self._own_executor = executor is None
        self._on_result = on_result
        self.sm = StateMachine("processing worker")
        self.stats = ProcessingStats()
        self.error: BaseException | None = None
        self.recent: deque[LiveResult] = deque(maxlen=64)
        self._pending: deque[_Pending] = deque()
        self._staged: list[_Pending] = []  # bursts to fit, waiting for a place in the pool
        self._calls_in_flight = 0
        self._cond = threading.Condition()
        self._sequence = 0
        self._detect_done = False
        self._abort = False
        self._detect_thread: threading.Thread | None = None
        self._publish_thread: threading.Thread | None = None

    # -- life cycle ---------------------------------------------------------------------------

    @property
    def state(self) -> RunState:
        """The worker's :class:`RunState`."""
        return self.sm.state

    def start(self) -> None:
        """Start the fit pool (if the worker owns one) and the two threads."""
        self.sm.move(RunState.STARTING)
        try:
            if self._executor is None:
                self._executor = make_fit_pool(self.settings.fit_workers)
        except BaseException as exc:
            self._fail(exc)
            raise
        self._detect_thread = threading.Thread(target=self._detect_loop, name="angvel-detect", daemon=True)
        self._publish_thread = threading.Thread(target=self._publish_loop, name="angvel-publish", daemon=True)
        self.sm.move(RunState.RUNNING)
        self._detect_thread.start()
        self._publish_thread.start()

    def finish(self, timeout_s: float) -> bool:
        """After the ring is closed: wait for every burst to be detected, fitted and
        published, at most ``timeout_s`` seconds. Fits still running when 80 % of that time
        is up are not waited for: they are published as ``skipped: stopped``. Then the
        threads end (and the pool, if owned). Returns True if the threads ended in time.
        Safe to call once the worker failed."""
        timeout = positive_float("timeout_s", timeout_s)
        deadline = time.monotonic() + timeout
        self.sm.move_if({RunState.RUNNING, RunState.STARTING}, RunState.STOPPING)
        threads = [t for t in (self._detect_thread, self._publish_thread) if t is not None]
        patience = time.monotonic() + 0.8 * timeout
        for t in threads:
            t.join(max(0.0, patience - time.monotonic()))
        if any(t.is_alive() for t in threads):
            self.abort()
            for t in threads:
                t.join(max(0.05, deadline - time.monotonic()))
        in_time = not any(t.is_alive() for t in threads)
        self._shutdown_pool()
        if not in_time:
            for t in threads:
                t.join(5.0)
            if any(t.is_alive() for t in threads):
                self._fail(SessionError("processing worker threads did not stop"))
        self.sm.move_if({RunState.STOPPING}, RunState.STOPPED)
        return in_time

    def abort(self) -> None:
        """Stop now: the detect thread leaves at its next read, pending fits are published as
        ``skipped: stopped``. Use :meth:`finish` afterwards to join."""
        with self._cond:
            self._abort = True
            self._cond.notify_all()

    def _shutdown_pool(self) -> None:
        if self._own_executor and self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)

    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
        log.error("processing worker failed: %s", exc, exc_info=exc)
        if self.sm.state not in FINAL_STATES:
            self.sm.move(RunState.FAILED)
        with self._cond:
            self._abort = True
            self._cond.notify_all()

    # -- detect thread ------------------------------------------------------------------------

    def _detect_loop(self) -> None:
        det = BurstDetector(self.detector_settings)
        chunk = self.settings.read_chunk
        try:
            while True:
                with self._cond:
                    if self._abort:
                        break
                # the detector decides a frame at a time: wait for the samples that complete one
                r = self._consumer.read(chunk, 0.25, min_samples=min(chunk, det.samples_to_frame))
                self._submit_staged(force=False)
                if r is None:
                    continue
                if r.overrun is not None:
                    lost = r.overrun
                    self.stats.overruns += 1
                    self.stats.lost_samples += lost.n_samples
                    log.warning(
                        "processing fell behind: samples %d..%d (%d) lost for detection",
                        lost.start, lost.stop, lost.n_samples,
                    )
                    self.bus.publish(LostSamples(lost.start, lost.stop, "processing", lost.reason))
                    for a in range(lost.start, lost.stop, NAN_PIECE):
                        n = min(NAN_PIECE, lost.stop - a)
                        self._enqueue(det.push(np.full(n, np.nan)))
                if r.samples.size:
                    self.stats.samples += int(r.samples.size)
                    self._enqueue(det.push(r.samples))
                if r.end_of_stream:
                    self._enqueue(det.finish())
                    self._submit_staged(force=True)
                    break
        except BaseException as exc:  # surfaced through state and error
            self._fail(exc)
        finally:
            self._consumer.close()
            with self._cond:
                # bursts never sent (the run was aborted) are published as skipped: stopped
                self.stats.queued_fits -= len(self._staged)
                self._staged = []
                self._detect_done = True
                self._cond.notify_all()

    def _enqueue(self, bursts: list[Burst]) -> None:
        s = self.settings
        for burst in bursts:
            seq = self._sequence
            self._sequence += 1
            self.stats.bursts += 1
            entry = _Pending(seq, burst)
            if not burst.ok:
                entry.result = LiveResult(seq, BurstResult(burst, None, None))
            else:
                with self._cond:
                    full = self.stats.queued_fits >= s.max_queued_bursts
                    if not full:
                        self.stats.queued_fits += 1
                if full:
                    entry.result = skipped(seq, burst, REASON_OVERLOAD)
            with self._cond:
                while len(self._pending) >= s.max_pending and not self._abort:
                    if self._staged:  # the head may be waiting for its batch: send it now
                        self._cond.release()
                        try:
                            self._submit_staged(force=True)
                        finally:
                            self._cond.acquire()
                        continue
                    self._cond.wait(0.5)
                if self._abort:
                    if entry.result is None:
                        self.stats.queued_fits -= 1
                    return
                self._pending.append(entry)
                self._cond.notify_all()
            if entry.result is None:
                self._staged.append(entry)
                self._submit_staged(force=len(self._staged) >= s.fit_batch)

    def _submit_staged(self, force: bool) -> None:
        """Send the bursts waiting for a batch to the pool in one call, when a place is free
        (fewer than two calls per fit process in flight) or ``force``. Detect thread only."""
        if not self._staged:
            return
        with self._cond:
            if not force and self._calls_in_flight >= 2 * self.settings.fit_workers:
                return
            self._calls_in_flight += 1
        batch, self._staged = self._staged, []
        assert self._executor is not None
        task = FitTask(tuple(e.burst for e in batch), self.fs, self.schema, self.preset,
                       self.detector_settings.tail_seed)
        try:
            future = self._executor.submit(fit_task, task)
        except BaseException:
            with self._cond:
                self._calls_in_flight -= 1
                self.stats.queued_fits -= len(batch)
            raise
        with self._cond:
            for i, e in enumerate(batch):
                e.index = i
                e.future = future
            self._cond.notify_all()
        n = len(batch)
        future.add_done_callback(lambda _f: self._fit_done(n))

    def _fit_done(self, n_bursts: int) -> None:
        with self._cond:
            self.stats.queued_fits -= n_bursts
            self._calls_in_flight -= 1
            self._cond.notify_all()

    # -- publish thread -----------------------------------------------------------------------

    def _publish_loop(self) -> None:
        try:
            while True:
                with self._cond:
                    while not (self._pending and self._pending[0].ready()):
                        if self._abort or (self._detect_done and not self._pending):
                            break
                        self._cond.wait(0.5)
                    aborting = self._abort
                    if not self._pending:
                        if self._detect_done or aborting:
                            break
                        continue
                    batch: list[_Pending] = []
                    while (
                        self._pending
                        and len(batch) < self.settings.predict_batch
                        and (aborting or self._pending[0].ready())
                    ):
                        batch.append(self._pending.popleft())
                    self._cond.notify_all()
                self._publish(batch)
        except BaseException as exc:
            self._fail(exc)
        finally:
            with self._cond:
                self._pending.clear()

    def _publish(self, batch: list[_Pending]) -> None:
        results: list[LiveResult] = []
        for entry in batch:
            if entry.result is not None:
                results.append(entry.result)
                continue
            fut = entry.future
            if fut is None or not fut.done():  # stopping: never sent, or not fitted in time
                if fut is not None:
                    fut.cancel()
                results.append(skipped(entry.sequence, entry.burst, REASON_STOPPED))
                continue
            try:
                res = fut.result()[entry.index]
            except cf.CancelledError:
                results.append(skipped(entry.sequence, entry.burst, REASON_STOPPED))
                continue
            except BrokenProcessPool as exc:
                raise SessionError(f"the fit processes died: {exc}") from exc
            results.append(LiveResult(entry.sequence, res))
        if self.predictor is not None:
            try:
                results = attach_estimates(results, self.predictor)
            except Exception as exc:  # the run goes on without Ω for this batch
                self.stats.predict_errors += 1
                log.error("predictor failed on a batch of %d results: %s", len(results), exc)
                results = [
                    r if not r.accepted else LiveResult(r.sequence, r.analysis, flags=FLAG_PREDICTOR_ERROR)
                    for r in results
                ]
        check = getattr(self.predictor, "run_check", None)
        if check is not None:
            results = [self._judge_run(check, r) for r in results]
        now = time.monotonic()
        for r in results:
            t_end = self.ring.arrival_time(r.burst.stop - 1)
            latency = None if t_end is None else max(0.0, now - t_end)
            if latency is not None:
                r = LiveResult(r.sequence, r.analysis, r.skip_reason, r.omega, r.omega_std, r.R, r.flags, latency)
                self.stats.latency.add(latency)
            self._count(r)
            self.bus.publish(r)
            self.recent.append(r)
            if self._on_result is not None:
                self._on_result(r)

    def _judge_run(self, check: RunCheck, r: LiveResult) -> LiveResult:
        """Feed the run-level check an estimated burst; once it has warned (one log line, kept
        in :attr:`ProcessingStats.run_warning`), every estimate is flagged as from a run unlike
        the model's scene."""
        if not r.accepted or r.omega is None or r.analysis.features is None:
            return r
        warning = check.add(burst_summary(r.analysis, self._feature_names, bool(r.flags & FLAG_BITS[FLAG_UNLIKE]),
                                          bool(r.flags & FLAG_BITS[FLAG_AMBIGUOUS]), check.expect))
        if warning is not None:
            self.stats.run_warning = warning
            log.warning("%s", warning)
        self.stats.tracer_radius_px = check.tracer_radius()
        if check.warning is not None and not r.flags & FLAG_BITS[FLAG_RUN]:
            return replace(r, flags=r.flags | FLAG_BITS[FLAG_RUN])
        return r

    def _count(self, r: LiveResult) -> None:
        st = self.stats
        st.published += 1
        if r.accepted:
            st.accepted += 1
        elif r.skip_reason == REASON_OVERLOAD:
            st.skipped_overload += 1
            st.count_reason(r.reason)
        elif r.skip_reason == REASON_STOPPED:
            st.skipped_stopped += 1
            st.count_reason(r.reason)
        else:
            st.rejected += 1
            st.count_reason(r.reason)
