"""Detect → fit over a work pool, with the results in burst order: the fan-out of
``angvel analyze --workers N --scheduler ...`` for signal files and recordings alike.

Detection runs once, in order, in the calling process: the streaming detector's noise floor
and open clusters carry over from one sample to the next, so a signal split among workers
would not give the same bursts — and detection is the cheap part (about 1/4 of the work
with the ``fast`` preset on the paper scene). The expensive part, the fit and the feature
vector of each burst (:func:`~angvel.instrument.signal.analysis.analyze_burst`), runs on the
pool's workers while a thread of the calling process goes on detecting the next blocks: what
has been detected goes to the pool as one group, in tasks of up to :data:`TASK_BURSTS` bursts
(fewer when the group is small, so that every worker gets some), and the next group is queued
behind the current one's last tasks. The results are reassembled in burst order before they
are yielded, so whatever consumes them in order (the Ω model's batches, the run check, the
output file) sees exactly what one worker gives.

Nothing depends on which worker fits a burst or when: the fitter draws nothing at random,
the extra parameterizations' tails come from a generator seeded by (tail seed, the burst's
core start, 1), the detector's tails by (tail seed, core start), and every fit runs with
BLAS limited to one thread (:func:`fit_bursts`), in this process and in the workers alike
(Dask's workers start with one BLAS thread anyway), and a fit does not depend on what else
lies in the process's memory (:data:`angvel.instrument.signal.fitter.MINPACK_PAD`). So the
results are the same to the bit whatever the pool (benchmarks/bench_analyze_workers.py
compares the output files byte for byte).
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.scheduler import WorkPool
from angvel.instrument.signal.analysis import BurstResult, analyze_burst
from angvel.instrument.signal.detector import Burst, BurstDetector, DetectorSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.fitter import GaussianFit
from angvel.instrument.signal.presets import FitPreset

#: Bursts fitted per task sent to a worker (about 0.3 s of work with the ``fast`` preset: the
#: per-task cost — pickling a few kB per burst, the BLAS limit — stays near 1 %).
TASK_BURSTS = 48
#: Detected blocks the detection thread may hold ahead of the fits (bounds the memory: a
#: block of 2¹⁸ samples of the paper scene holds some 40 bursts of a few kB each).
BLOCKS_AHEAD = 32

#: What a worker sends back for one burst: (fit, features, features of the extra
#: parameterizations) — the burst itself stays in the calling process.
Fitted = tuple[GaussianFit | None, np.ndarray | None, tuple[np.ndarray, ...]]


def fit_bursts(bursts: Sequence[Burst], fs: float, schema: FeatureSchema, preset: FitPreset, seed: int) -> list[Fitted]:
    """Fit and parameterize ``bursts`` (a worker's task; also run in-process): for each burst,
    the (fit, features, extra parameterizations' features) of
    :func:`~angvel.instrument.signal.analysis.analyze_burst` with sample rate ``fs`` (Hz),
    feature ``schema``, fitter ``preset`` and tail ``seed``. BLAS is limited to one thread
    meanwhile (the fits are small; several workers must not oversubscribe the cores, and every
    process computes with the same threading). A rejected burst gives (None, None, ()).
    Raises ParameterError as analyze_burst does."""
    from threadpoolctl import threadpool_limits

    out: list[Fitted] = []
    with threadpool_limits(limits=1, user_api="blas"):
        for b in bursts:
            r = analyze_burst(b, fs, schema, preset, seed)
            out.append((r.fit, r.features, r.reparam_features))
    return out


def _fit_task(key: int, bursts: Sequence[Burst], fs: float, schema: FeatureSchema, preset: FitPreset,
              seed: int) -> tuple[int, list[Fitted]]:
    """One task on the pool: the task's number and :func:`fit_bursts` of its bursts."""
    return key, fit_bursts(bursts, fs, schema, preset, seed)


@dataclass(frozen=True)
class DetectedBlock:
    """The bursts the detector decided after one block of samples: bursts (in order of time)
    and n_samples, the block's length (samples; 0 for the end of data)."""

    bursts: list[Burst]
    n_samples: int


def detect_blocks(
    blocks: Iterable[np.ndarray], settings: DetectorSettings, transform: Callable[[Burst], Burst] | None = None
) -> Generator[DetectedBlock, None, None]:
    """Stream ``blocks`` (1-D arrays of samples, V, in order) through one
    :class:`~angvel.instrument.signal.detector.BurstDetector` with ``settings``; yields, per
    block and once more at the end of data, the bursts it decided (mapped through
    ``transform``, e.g. a shift to run sample indices). Raises ParameterError for a block
    that is not 1-D."""
    det = BurstDetector(settings)
    for block in blocks:
        bursts = det.push(block)
        yield DetectedBlock([transform(b) for b in bursts] if transform else bursts, int(np.size(block)))
    bursts = det.finish()
    yield DetectedBlock([transform(b) for b in bursts] if transform else bursts, 0)


def signal_blocks(signal: np.ndarray, chunk: int) -> Iterator[np.ndarray]:
    """``signal`` (1-D, any real dtype; a memory map is read block by block) in blocks of
    ``chunk`` samples as float64 V. Raises ParameterError for chunk < 1."""
    if chunk < 1:
        raise ParameterError(f"chunk must be >= 1 sample, got {chunk}")
    for a in range(0, signal.shape[0], chunk):
        yield np.asarray(signal[a : a + chunk], dtype=np.float64)


def analyze_blocks(
    blocks: Iterable[np.ndarray],
    settings: DetectorSettings,
    schema: FeatureSchema,
    preset: FitPreset,
    pool: WorkPool | None = None,
    *,
    transform: Callable[[Burst], Burst] | None = None,
    progress: Callable[[int], None] | None = None,
    task_bursts: int = TASK_BURSTS,
    blocks_ahead: int = BLOCKS_AHEAD,
) -> Iterator[BurstResult]:
    """Detect and parameterize every burst of a stream of sample ``blocks`` (1-D, V, in
    order), yielding one :class:`~angvel.instrument.signal.analysis.BurstResult` per burst in
    order of time — the same results, to the bit, in the same order, whatever ``pool`` runs
    the fits (module docstring).

    settings: the detector's (its ``fs`` in Hz and ``tail_seed`` are the fit's too); schema,
    preset: the feature schema and fitter preset; pool: a :class:`~angvel.instrument.scheduler.WorkPool`
    from :func:`~angvel.instrument.scheduler.open_pool` (None, or a pool that runs in this
    process: everything in order here); transform: applied to each burst before it is fitted
    (a recording's shift to run indices — the extra parameterizations are seeded by the
    shifted core start); progress: called with the number of samples of each block once its
    bursts' results have all been yielded; task_bursts: bursts per task; blocks_ahead: blocks
    the detection thread may run ahead of the fits. Raises ParameterError for a bad block,
    task_bursts or blocks_ahead; an exception of a fit is re-raised here."""
    if task_bursts < 1:
        raise ParameterError(f"task_bursts must be >= 1, got {task_bursts}")
    if blocks_ahead < 1:
        raise ParameterError(f"blocks_ahead must be >= 1, got {blocks_ahead}")
    detected = detect_blocks(blocks, settings, transform)
    args = (settings.fs, schema, preset, settings.tail_seed)
    if pool is None or pool.executor is None:
        for block in detected:
            fitted = iter(fit_bursts([b for b in block.bursts if b.ok], *args))
            yield from _assemble(block, fitted)
            if progress is not None and block.n_samples:
                progress(block.n_samples)
        return
    yield from _pooled(detected, pool, args, progress, task_bursts, blocks_ahead)


def _assemble(block: DetectedBlock, fitted: Iterator[Fitted]) -> Iterator[BurstResult]:
    """The block's results in order: fitted ones from ``fitted`` (in the order of the block's
    bursts that go to the fitter), the detector's rejections as they are."""
    for b in block.bursts:
        if b.ok:
            fit, feats, extra = next(fitted)
            yield BurstResult(b, fit, feats, extra)
        else:
            yield BurstResult(b, None, None)


class _End:
    """The detection thread's last item: ``error`` is what stopped it (None: end of data)."""

    def __init__(self, error: BaseException | None = None) -> None:
        self.error = error


@dataclass
class _Lane:
    """A group of tasks on the pool: its results (``map_unordered``), how many tasks it has
    and how many results have come."""

    results: Iterator[tuple[int, list[Fitted]]]
    n_tasks: int
    received: int = 0


def _pooled(
    detected: Generator[DetectedBlock, None, None],
    pool: WorkPool,
    args: tuple,
    progress: Callable[[int], None] | None,
    task_bursts: int,
    blocks_ahead: int,
) -> Iterator[BurstResult]:
    """Detection in a thread of this process, at most ``blocks_ahead`` blocks ahead; the fits
    of the blocks detected so far go to the pool as one group (one ``map_unordered``), and the
    next group is submitted as soon as the current one's last tasks are on the workers, so no
    worker waits for a group's slowest task; results are yielded in order as soon as the
    blocks before them are complete."""
    q: queue.Queue = queue.Queue(maxsize=blocks_ahead)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for block in detected:
                if not put(block):
                    return
        except BaseException as exc:  # re-raised in the consumer
            put(_End(exc))
            return
        put(_End())

    in_flight = 2 * pool.n_workers
    waiting: deque[tuple[DetectedBlock, range]] = deque()  # taken from the queue, not yet yielded
    done: dict[int, list[Fitted]] = {}  # results by task number
    lanes: deque[_Lane] = deque()  # groups on the pool, oldest first
    n_tasks = 0
    end: _End | None = None

    def take(block: bool) -> _Lane | None:
        """The blocks detected so far as a group on the pool (None: nothing to fit, or with
        block=False nothing detected yet)."""
        nonlocal n_tasks, end
        try:
            item = q.get(block=block)
        except queue.Empty:
            return None
        group: list[DetectedBlock] = []
        while True:
            if isinstance(item, _End):
                end = item
                break
            group.append(item)
            if len(group) >= blocks_ahead:
                break
            try:
                item = q.get_nowait()
            except queue.Empty:
                break
        to_fit = [[b for b in blk.bursts if b.ok] for blk in group]
        # at least two tasks per worker when the group allows: a small group (the first) keeps
        # every worker busy
        size = max(1, min(task_bursts, -(-sum(map(len, to_fit)) // in_flight)))
        tasks: list[tuple] = []
        for blk, ok in zip(group, to_fit):
            first = n_tasks + len(tasks)
            for a in range(0, len(ok), size):
                tasks.append((n_tasks + len(tasks), ok[a : a + size], *args))
            waiting.append((blk, range(first, n_tasks + len(tasks))))
        n_tasks += len(tasks)
        if not tasks:
            return None
        return _Lane(iter(pool.map_unordered(_fit_task, tasks, in_flight)), len(tasks))

    def receive(lane: _Lane) -> bool:
        """Wait for the lane's next result; False when it has none left."""
        try:
            key, fitted = next(lane.results)
        except StopIteration:
            return False
        done[key] = fitted
        lane.received += 1
        return True

    def ready() -> Iterator[BurstResult]:
        """Yield the leading blocks whose fits are all done, in order."""
        while waiting and all(k in done for k in waiting[0][1]):
            blk, keys = waiting.popleft()
            yield from _assemble(blk, iter([f for k in keys for f in done.pop(k)]))
            if progress is not None and blk.n_samples:
                progress(blk.n_samples)

    thread = threading.Thread(target=produce, name="angvel-analyze-detect", daemon=True)
    thread.start()
    try:
        while lanes or end is None:
            if not lanes:
                lane = take(block=True)
                if lane is not None:
                    lanes.append(lane)
                yield from ready()
                continue
            lane = lanes[0]
            if not receive(lane):
                lanes.popleft()
                continue
            yield from ready()
            if len(lanes) == 1 and end is None and lane.received >= lane.n_tasks - in_flight:
                # the group's last tasks are on the workers: queue the next group behind them
                following = take(block=False)
                if following is not None:
                    lanes.append(following)
                    receive(following)  # submits its first tasks
                yield from ready()
        yield from ready()
        if waiting:
            raise RuntimeError(f"the pool never returned the fits of {len(waiting)} detected blocks")
        if end is not None and end.error is not None:
            raise end.error
    finally:
        stop.set()
        thread.join()
        detected.close()
