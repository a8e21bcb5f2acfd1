"""Statistics that stay the same size however long a run lasts.

A daemon runs for weeks; anything kept per burst would grow without bound. These hold a
fixed amount of memory, set when they are made:

- :class:`RunningMoments` — count, mean and variance by Welford's update (exact up to
  floating-point rounding; no values kept).
- :class:`LogHistogram` — counts in logarithmically spaced bins between ``low`` and ``high``,
  so a quantile of everything ever added is known to a *relative* accuracy: the value
  returned is the geometric centre of the bin holding the quantile, within a factor
  ``sqrt(ratio)`` of the exact order statistic (``ratio`` = 1.01: ±0.5 %). Values below
  ``low`` (zero included) or above ``high`` are counted in an underflow / overflow bin and
  reported as ``low`` / ``high``.
- :class:`RecentWindow` — the last ``capacity`` values in a preallocated ring, for exact
  quantiles of recent values.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from angvel.instrument.errors import ParameterError


@dataclass
class RunningMoments:
    """Count, mean and sum of squared deviations of the values added (Welford).

    n: values added; mean: their mean; m2: Σ (x − mean)²; ``sum_sq`` keeps Σ x² for an RMS.
    Non-finite values are ignored (counted in ``skipped``).
    """

    n: int = 0
    mean: float = 0.0
    m2: float = 0.0
    sum_sq: float = 0.0
    skipped: int = 0

    def add(self, x: float) -> None:
        """Add one value."""
        x = float(x)
        if not math.isfinite(x):
            self.skipped += 1
            return
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self.m2 += d * (x - self.mean)
        self.sum_sq += x * x

    def extend(self, values: Iterable[float]) -> None:
        """Add every value of ``values``."""
        for v in values:
            self.add(v)

    @property
    def variance(self) -> float:
        """Sample variance (ddof 1); 0 for fewer than two values."""
        return self.m2 / (self.n - 1) if self.n > 1 else 0.0

    @property
    def std(self) -> float:
        """Sample standard deviation (ddof 1); 0 for fewer than two values."""
        return math.sqrt(max(self.variance, 0.0))

    @property
    def rms(self) -> float:
        """Root mean square of the values (0 when there are none)."""
        return math.sqrt(self.sum_sq / self.n) if self.n else 0.0


@dataclass
class LogHistogram:
    """Quantiles of every value added, to a relative accuracy, in a fixed number of bins
    (see the module docstring). low, high: the binned range (> 0); ratio: width of a bin
    (upper edge / lower edge, > 1). Raises ParameterError for a bad range or ratio."""

    low: float
    high: float
    ratio: float = 1.01
    counts: np.ndarray = field(init=False, repr=False)
    underflow: int = field(init=False, default=0)
    overflow: int = field(init=False, default=0)
    n: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if not (0 < self.low < self.high and math.isfinite(self.high)):
            raise ParameterError(f"log histogram needs 0 < low < high, got low {self.low!r}, high {self.high!r}")
        if not (self.ratio > 1 and math.isfinite(self.ratio)):
            raise ParameterError(f"log histogram bin ratio must be > 1, got {self.ratio!r}")
        self._log_low = math.log(self.low)
        self._log_ratio = math.log(self.ratio)
        n_bins = int(math.ceil((math.log(self.high) - self._log_low) / self._log_ratio))
        self.counts = np.zeros(n_bins, dtype=np.int64)

    @property
    def relative_accuracy(self) -> float:
        """Largest relative error of a quantile inside [low, high]: sqrt(ratio) − 1."""
        return math.sqrt(self.ratio) - 1.0

    def add(self, x: float) -> None:
        """Count one value (NaN is ignored)."""
        x = float(x)
        if math.isnan(x):
            return
        self.n += 1
        if x < self.low:
            self.underflow += 1
        elif x >= self.high:
            self.overflow += 1
        else:
            k = int((math.log(x) - self._log_low) / self._log_ratio)
            self.counts[min(k, self.counts.size - 1)] += 1

    def quantile(self, q: float) -> float | None:
        """The ``q``-quantile (0 ≤ q ≤ 1) of the values added — the order statistic of rank
        ``round(q·(n−1))``, as the geometric centre of its bin — or None when empty."""
        if self.n == 0:
            return None
        if not 0.0 <= q <= 1.0:
            raise ParameterError(f"quantile must be in [0, 1], got {q!r}")
        rank = int(round(q * (self.n - 1)))  # 0-based
        if rank < self.underflow:
            return self.low
        rank -= self.underflow
        cum = np.cumsum(self.counts)
        if rank >= int(cum[-1]):
            return self.high
        k = int(np.searchsorted(cum, rank, side="right"))
        return math.exp(self._log_low + (k + 0.5) * self._log_ratio)

    def quantiles(self, qs: Sequence[float]) -> tuple[float, ...] | None:
        """Several quantiles at once (None when empty)."""
        if self.n == 0:
            return None
        return tuple(self.quantile(q) for q in qs)  # type: ignore[misc]


class RecentWindow:
    """The most recent ``capacity`` values in a preallocated float64 ring (older ones are
    overwritten). Raises ParameterError for capacity < 1."""

    def __init__(self, capacity: int) -> None:
        if int(capacity) < 1:
            raise ParameterError(f"window capacity must be >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self._buf = np.zeros(self.capacity, dtype=np.float64)
        self.added = 0  # values added in total

    def __len__(self) -> int:
        return min(self.added, self.capacity)

    def add(self, x: float) -> None:
        """Keep ``x`` (the oldest kept value goes when the window is full)."""
        self._buf[self.added % self.capacity] = float(x)
        self.added += 1

    def values(self) -> np.ndarray:
        """The kept values, oldest first (a copy)."""
        n = len(self)
        if self.added <= self.capacity:
            return self._buf[:n].copy()
        k = self.added % self.capacity
        return np.concatenate([self._buf[k:], self._buf[:k]])

    def percentiles(self, qs: Sequence[float]) -> tuple[float, ...] | None:
        """Exact percentiles (``qs`` in %) of the kept values (numpy's linear interpolation),
        or None when empty."""
        if not self.added:
            return None
        return tuple(float(v) for v in np.percentile(self._buf[: len(self)], qs))
