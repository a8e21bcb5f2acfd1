"""The ring buffer between the DAQ thread and its consumers (DESIGN.md, "Data flow, live").

One producer (the DAQ thread) writes samples into one preallocated float64 array; every
sample has a 64-bit *run index* that only grows (index ``i`` lives in slot ``i % capacity``).
Several consumers (recorder, processing worker, a display) each read with their own cursor.
The producer never waits for a consumer — a DAQ cannot be paused — so a consumer that falls
more than ``capacity`` samples behind loses the oldest samples. It is told so explicitly:
its next read carries an *overrun*, the exact range ``[start, stop)`` it lost, and its
counters grow; the samples it does get are never torn (a copy that the producer overwrote
while it was being taken is detected afterwards and counted as lost too).

Samples the DAQ itself never delivered (a gap in the device's counter) are written as NaN
and listed as *gaps*; every read reports the gaps that touch the range it returned, so the
recorder can list them and the detector sees non-finite samples there.

The buffer is allocated once; a write copies into it in at most two slices (no ``np.roll``,
no per-write allocation); a read returns a fresh copy (:meth:`RingConsumer.read`) or fills a
caller's preallocated array (:meth:`RingConsumer.read_into`). All waits block on a condition
variable with a timeout.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from angvel.instrument.acquire.errors import StateError
from angvel.instrument.checks import integer, positive_float
from angvel.instrument.errors import ParameterError

#: Why a consumer lost samples (the ``reason`` of its overrun ranges).
REASON_OVERRUN = "consumer fell behind the ring buffer"


@dataclass(frozen=True)
class SampleRange:
    """Run sample indices ``[start, stop)`` and why they matter (``reason``: why they were lost)."""

    start: int
    stop: int
    reason: str = ""

    @property
    def n_samples(self) -> int:
        """Number of samples in the range."""
        return self.stop - self.start


@dataclass(frozen=True)
class RingRead:
    """What one read returned.

    first_index: run index of ``samples[0]``; samples: float64 V (a copy, or a view of the
    caller's array for :meth:`RingConsumer.read_into`); overrun: the range this consumer lost
    immediately before ``first_index`` (None if none); gaps: source gaps (NaN-filled) that touch
    ``[overrun.start or first_index, stop_index)``; end_of_stream: the producer has closed the
    ring and this consumer has now read everything.
    """

    first_index: int
    samples: np.ndarray
    overrun: SampleRange | None = None
    gaps: tuple[SampleRange, ...] = ()
    end_of_stream: bool = False

    @property
    def stop_index(self) -> int:
        """Run index one past the last sample returned."""
        return self.first_index + int(self.samples.size)


class RingBuffer:
    """Fixed-capacity sample ring with a 64-bit run index; one producer, many consumers.

    capacity: samples held (the oldest are overwritten); arrival_slots: how many writes the
    arrival-time table remembers (for latency: :meth:`arrival_time`); max_gaps: source gaps
    remembered. Raises ParameterError for a non-positive size.
    """

    def __init__(self, capacity: int, *, arrival_slots: int = 8192, max_gaps: int = 4096) -> None:
        cap = integer("capacity", capacity)
        if cap < 1:
            raise ParameterError(f"ring capacity must be >= 1 sample, got {capacity!r}")
        slots = integer("arrival_slots", arrival_slots)
        if slots < 1:
            raise ParameterError(f"arrival_slots must be >= 1, got {arrival_slots!r}")
        self.capacity = cap
        self._buf = np.zeros(cap, dtype=np.float64)
        self._lock = threading.Lock()
        self._data = threading.Condition(self._lock)
        self._head = 0  # committed: samples [.., head) are readable
        self._reserved = 0  # the producer may be writing slots of samples [head, reserved)
        self._closed = False
        self._writing = False
        self._gaps: deque[SampleRange] = deque(maxlen=integer("max_gaps", max_gaps))
        self._arrival_stop = np.zeros(slots, dtype=np.int64)
        self._arrival_time = np.zeros(slots, dtype=np.float64)
        self._arrivals = 0  # arrival entries written in total
        self.lost_at_source = 0  # samples the producer declared as gaps

    # -- producer side ------------------------------------------------------------------------

    @property
    def head(self) -> int:
        """Run index of the next sample the producer will write."""
        return self._head

    @property
    def closed(self) -> bool:
        """True once the producer called :meth:`close`."""
        return self._closed

    def write(self, samples: np.ndarray, first_index: int | None = None, arrival: float | None = None) -> None:
        """Append samples (1-D, V). ``first_index`` (if given) must equal :attr:`head` — declare
        a source gap with :meth:`write_gap` first. ``arrival``: monotonic time the samples
        reached the host (default: now). Raises ParameterError for bad input, StateError after
        :meth:`close` or if two producers write at once.
        """
        x = np.asarray(samples)
        if x.ndim != 1:
            raise ParameterError(f"ring samples must be 1-D, got shape {x.shape}")
        self._put(x, None, first_index, arrival)

    def write_gap(self, stop: int, reason: str, arrival: float | None = None) -> SampleRange | None:
        """Declare that samples ``[head, stop)`` never arrived (``reason``); they are stored as
        NaN and reported as a gap to every consumer. Returns the gap (None if empty)."""
        stop = integer("stop", stop)
        start = self._head
        if stop < start:
            raise ParameterError(f"gap stop {stop} is before the ring head {start}")
        if stop == start:
            return None
        gap = SampleRange(start, stop, reason)
        with self._lock:
            self._gaps.append(gap)
            self.lost_at_source += gap.n_samples
        self._put(None, stop - start, start, arrival)
        return gap

    def close(self) -> None:
        """End of the stream: consumers read what is left, then get ``end_of_stream``. Idempotent."""
        with self._lock:
            self._closed = True
            self._data.notify_all()

    def _put(self, x: np.ndarray | None, n_fill: int | None, first_index: int | None, arrival: float | None) -> None:
        n = int(x.size) if x is not None else int(n_fill or 0)
        cap = self.capacity
        with self._lock:
            if self._closed:
                raise StateError("ring buffer: write after close()")
            if self._writing:
                raise StateError("ring buffer: two producers write at once (one producer only)")
            start = self._head
            if first_index is not None and first_index != start:
                raise ParameterError(
                    f"ring write at index {first_index}, but the next index is {start} "
                    "(declare lost samples with write_gap)"
                )
            if n == 0:
                return
            self._writing = True
            self._reserved = start + n
        try:
            keep = min(n, cap)  # only the last `capacity` samples of a huge write survive
            pos = (start + n - keep) % cap
            first = min(keep, cap - pos)
            if x is not None:
                src = x[n - keep :]
                self._buf[pos : pos + first] = src[:first]
                self._buf[: keep - first] = src[first:]
            else:
                self._buf[pos : pos + first] = np.nan
                self._buf[: keep - first] = np.nan
        finally:
            t = time.monotonic() if arrival is None else float(arrival)
            with self._lock:
                self._head = start + n
                self._writing = False
                slot = self._arrivals % self._arrival_stop.size
                self._arrival_stop[slot] = start + n
                self._arrival_time[slot] = t
                self._arrivals += 1
                self._data.notify_all()

    # -- consumer side ------------------------------------------------------------------------

    def consumer(self, name: str, start: int | None = None) -> RingConsumer:
        """A new consumer whose cursor starts at ``start`` (default: :attr:`head`, i.e. it sees
        only samples written from now on). Raises ParameterError for a start beyond the head."""
        with self._lock:
            cursor = self._head if start is None else integer("start", start)
            if cursor > self._head or cursor < 0:
                raise ParameterError(f"consumer {name!r}: start {cursor} is outside 0..{self._head}")
        return RingConsumer(self, name, cursor)

    def arrival_time(self, index: int) -> float | None:
        """Monotonic time (s) at which sample ``index`` was written, or None if it is not written
        yet or older than the arrival table remembers."""
        with self._lock:
            total = self._arrivals
            slots = self._arrival_stop.size
            lo = max(0, total - slots)
            if total == 0 or index < 0 or index >= self._arrival_stop[(total - 1) % slots]:
                return None
            hi = total - 1
            # smallest entry j in [lo, hi] with stop_j > index (binary search over the ring)
            a, b = lo, hi
            while a < b:
                mid = (a + b) // 2
                if self._arrival_stop[mid % slots] > index:
                    b = mid
                else:
                    a = mid + 1
            if a == lo and lo > 0:
                return None  # the write that carried it is no longer in the table
            return float(self._arrival_time[a % slots])

    def _gaps_between(self, a: int, b: int) -> tuple[SampleRange, ...]:
        return tuple(g for g in self._gaps if g.stop > a and g.start < b)


class RingConsumer:
    """One reader of a :class:`RingBuffer`, with its own cursor and loss counters.

    Made by :meth:`RingBuffer.consumer`. A consumer is used from one thread. ``overruns``:
    how many times it fell behind; ``lost_samples``: samples it lost in total.
    """

    def __init__(self, ring: RingBuffer, name: str, cursor: int) -> None:
        self.ring = ring
        self.name = name
        self._cursor = cursor
        self.overruns = 0
        self.lost_samples = 0
        self.closed = False

    @property
    def cursor(self) -> int:
        """Run index of the next sample this consumer will read."""
        return self._cursor

    @property
    def behind(self) -> int:
        """Samples written but not yet read by this consumer (may exceed the capacity)."""
        return self.ring.head - self._cursor

    def read(self, max_samples: int, timeout_s: float, min_samples: int = 1) -> RingRead | None:
        """Up to ``max_samples`` new samples as a fresh float64 copy, waiting at most
        ``timeout_s`` seconds for ``min_samples`` of them (a reader that works in blocks, e.g. the
        recorder, takes fewer, larger reads; at the timeout it gets what there is). Returns None
        on a timeout with nothing new. At the end of the stream it returns a read with no
        samples and ``end_of_stream=True``."""
        return self._read(integer("max_samples", max_samples), timeout_s, None, integer("min_samples", min_samples))

    def read_into(self, out: np.ndarray, timeout_s: float, min_samples: int = 1) -> RingRead | None:
        """As :meth:`read`, but fills ``out`` (1-D float64, preallocated) and returns a view of
        it, so a steady reader allocates nothing per read."""
        if out.ndim != 1 or out.dtype != np.float64:
            raise ParameterError(f"read_into needs a 1-D float64 array, got {out.dtype} {out.shape}")
        return self._read(int(out.size), timeout_s, out, integer("min_samples", min_samples))

    def close(self) -> None:
        """Detach from the ring (the ring keeps no reference; this marks the consumer done)."""
        self.closed = True

    def _read(self, max_samples: int, timeout_s: float, out: np.ndarray | None, min_samples: int = 1) -> RingRead | None:
        if self.closed:
            raise StateError(f"ring consumer {self.name!r} is closed")
        if max_samples < 1:
            raise ParameterError(f"max_samples must be >= 1, got {max_samples}")
        if min_samples < 1:
            raise ParameterError(f"min_samples must be >= 1, got {min_samples}")
        timeout = positive_float("timeout_s", timeout_s)
        want = min(min_samples, max_samples)
        ring = self.ring
        cap = ring.capacity
        deadline = time.monotonic() + timeout
        with ring._lock:
            while ring._head - self._cursor < want and not ring._closed:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                ring._data.wait(remaining)
            if self._cursor >= ring._head:
                if not ring._closed:
                    return None  # the timeout, with nothing new
                return RingRead(self._cursor, _empty(out), None, (), True)  # closed and drained
            begin = self._cursor
            a = begin
            lost_from: int | None = None
            oldest = ring._reserved - cap
            if a < oldest:
                lost_from, a = a, oldest
            b = min(ring._head, a + max_samples)
        dest = np.empty(b - a, dtype=np.float64) if out is None else out[: b - a]
        pos = a % cap
        first = min(b - a, cap - pos)
        dest[:first] = ring._buf[pos : pos + first]
        dest[first:] = ring._buf[: b - a - first]
        with ring._lock:
            oldest_now = ring._reserved - cap
            gaps = ring._gaps_between(begin, b)
            end = ring._closed and b >= ring._head
        if oldest_now > a:
            # the producer overwrote the start of what we copied while we copied it
            cut = min(oldest_now, b) - a
            if lost_from is None:
                lost_from = a
            dest = dest[cut:]
            a += cut
        overrun = None
        if lost_from is not None and a > lost_from:
            overrun = SampleRange(lost_from, a, REASON_OVERRUN)
            self.overruns += 1
            self.lost_samples += overrun.n_samples
        self._cursor = b
        return RingRead(a, dest, overrun, gaps, end)


def _empty(out: np.ndarray | None) -> np.ndarray:
    return np.empty(0, dtype=np.float64) if out is None else out[:0]
