"""Min/max decimation of the live signal for display (no Qt here).

The trace shows a few seconds of a 100 kS/s (or faster) stream on a plot a thousand or so
pixels wide. Drawing every sample would cost ~10⁵ points per frame; instead every *bin* of
``samples_per_bin`` consecutive samples becomes its minimum and maximum — one vertical
stroke per pixel column — which keeps every burst peak visible (a mean would flatten it).

:class:`TraceDecimator` turns the ring buffer's chunks into bins incrementally (it carries
the partial last bin over to the next chunk, so a bin never straddles two calls
differently from one big call), and :class:`TraceHistory` keeps the last ``n_bins`` bins
in preallocated arrays (a circular buffer: no per-frame ``np.roll``, no growth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError


@dataclass(frozen=True)
class TraceBins:
    """Finished bins: ``first_bin`` is the number of the first one (bin k covers run samples
    ``[k·samples_per_bin, (k+1)·samples_per_bin)``); ``lo``/``hi`` their min/max (V; NaN where
    the bin holds only lost samples)."""

    first_bin: int
    lo: np.ndarray
    hi: np.ndarray

    @property
    def n(self) -> int:
        """Number of bins."""
        return int(self.lo.size)


class TraceDecimator:
    """Incremental min/max decimation of a sample stream into fixed bins.

    samples_per_bin: samples per bin (≥ 1). Raises ParameterError otherwise. Feed chunks in
    run order with :meth:`feed`; a gap (samples the display consumer lost) restarts the bin
    grid at the next chunk's first index.
    """

    def __init__(self, samples_per_bin: int) -> None:
        if int(samples_per_bin) < 1:
            raise ParameterError(f"samples_per_bin must be >= 1, got {samples_per_bin!r}")
        self.samples_per_bin = int(samples_per_bin)
        self._next_index: int | None = None  # run index of the next expected sample
        self._carry = np.empty(0, dtype=np.float64)  # samples of the unfinished bin

    def feed(self, first_index: int, samples: np.ndarray) -> TraceBins | None:
        """Add ``samples`` (V) starting at run index ``first_index``; returns the bins that
        are now complete (None if none)."""
        n = self.samples_per_bin
        x = np.asarray(samples, dtype=np.float64)
        if self._next_index is None or first_index != self._next_index:
            # first chunk or a jump: align to the bin grid, dropping the partial bin
            skip = (-first_index) % n
            x = x[skip:]
            first_index += skip
            self._carry = np.empty(0, dtype=np.float64)
            start_of_carry = first_index
        else:
            start_of_carry = first_index - self._carry.size
        self._next_index = first_index + x.size
        if self._carry.size:
            x = np.concatenate([self._carry, x])
        whole = (x.size // n) * n
        self._carry = x[whole:].copy()
        if whole == 0:
            return None
        blocks = x[:whole].reshape(-1, n)
        with np.errstate(all="ignore"):
            finite = np.isfinite(blocks)
            lo = np.where(finite, blocks, np.inf).min(axis=1)
            hi = np.where(finite, blocks, -np.inf).max(axis=1)
        empty = ~finite.any(axis=1)
        lo[empty] = np.nan
        hi[empty] = np.nan
        return TraceBins(start_of_carry // n, lo, hi)


class TraceHistory:
    """The last ``n_bins`` decimated bins, in preallocated circular arrays.

    Raises ParameterError for ``n_bins < 2``.
    """

    def __init__(self, n_bins: int) -> None:
        if int(n_bins) < 2:
            raise ParameterError(f"n_bins must be >= 2, got {n_bins!r}")
        self.capacity = int(n_bins)
        self._bin = np.zeros(self.capacity, dtype=np.int64)
        self._lo = np.full(self.capacity, np.nan)
        self._hi = np.full(self.capacity, np.nan)
        self._count = 0  # bins written in total

    def clear(self) -> None:
        """Forget every bin."""
        self._count = 0

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    @property
    def last_bin(self) -> int | None:
        """Number of the newest bin, or None when empty."""
        if self._count == 0:
            return None
        return int(self._bin[(self._count - 1) % self.capacity])

    def extend(self, bins: TraceBins) -> None:
        """Append finished bins (only the newest ``capacity`` of a large batch are kept)."""
        n = bins.n
        if n == 0:
            return
        keep = min(n, self.capacity)
        nums = np.arange(bins.first_bin + n - keep, bins.first_bin + n, dtype=np.int64)
        pos = (self._count + np.arange(n - keep, n)) % self.capacity
        self._bin[pos] = nums
        self._lo[pos] = bins.lo[n - keep :]
        self._hi[pos] = bins.hi[n - keep :]
        self._count += n

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bin numbers, lo, hi), oldest first (copies)."""
        m = len(self)
        if m == 0:
            e = np.empty(0)
            return e.astype(np.int64), e, e
        idx = (np.arange(self._count - m, self._count)) % self.capacity
        return self._bin[idx], self._lo[idx], self._hi[idx]

    def envelope(self, seconds_per_bin: float) -> tuple[np.ndarray, np.ndarray]:
        """The min/max envelope as one connected polyline: for each bin a vertical stroke
        from its min to its max at the bin's start time (s). Returns (x, y), 2 points per bin;
        bins with only lost samples are left out."""
        b, lo, hi = self.snapshot()
        ok = np.isfinite(lo)
        t = b[ok] * seconds_per_bin
        x = np.repeat(t, 2)
        y = np.column_stack([lo[ok], hi[ok]]).ravel()
        return x, y
