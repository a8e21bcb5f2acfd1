"""The regressor's input: a named, versioned feature schema (paper Sec. 4.2).

Schema ``angvel.features.v1`` has 29 numbers for l = ±4 (8 Gaussian slots): fit quality
(r², normalized max error), the rect-effective time, the burst duration (10 %–90 % of the
cumulative area), the 8 amplitudes normalized to the largest, the 7 centre offsets relative
to the earliest centre, the 8 widths, the peak SNR and the number of Gaussians of the first
fit. Gaussians are ordered by centre; unused slots are zero.

Schema ``angvel.features.v2`` appends the burst's shape, which the fit summarizes only
partly: the detected core (baseline removed), lightly smoothed, resampled to 32 points and
divided by its maximum, and the natural log of the core's duration in s — an input that does
not depend on the random tails (see ``../shared/facts/REGRESSION_NOTES.md``).

Schema ``angvel.features.v3`` defines every input on the burst's own scale instead of on
thresholds relative to the noise (issue 11), so the features of one transit do not move with
the detector noise σ, the gain or a DC offset:

- the fit has a fixed K = 2|l| Gaussians (``fit_burst(..., fixed_k=True)``): the number of
  Gaussians no longer follows the noise level;
- the *core* is the span where the burst, baseline removed and smoothed over 1/16 of its core
  (``CORE_SMOOTHING_PER_CORE``), is at least ``CORE_FRACTION`` = 0.1 of its peak G (the
  vertex of a least-squares parabola at the smoothed maximum) — not where a copy crosses the
  detector's k·σ threshold;
- rect_time = ∫_core (V − b) dt / G (s), b the baseline; duration_10_90 = time between 10 %
  and 90 % of ∫_core (V − b) dt (s); amplitudes A_n / the largest; centre offsets μ_n −
  t_core_start (s); widths σ_n (s); shape = the mean of V − b over each of 32 equal
  intervals of the core divided by its mean over the whole core (area-normalized: the 32
  values average 1); log_core_duration = ln(core duration / s);
- peak SNR stays as a separate input, and r², max error and n_gaussians_first (v3: the
  number of seed peaks, prominence ≥ ``seed_prominence`` × the peak) remain fit-quality
  inputs (they do depend on the noise, by definition).

Schema ``angvel.features.v4`` is v3 without the Gaussian slots (amplitudes, centre offsets
and widths): 39 inputs — r², max error, rect_time, duration_10_90, peak SNR,
n_gaussians_first, the 32 shape values and log_core_duration, each defined as in v3. The fit
(K = 2|l|) still decides acceptance and gives the fit-quality inputs, but its Gaussians'
parameters do not enter: with 2|l| non-orthogonal Gaussians the fit switches between local
minima as the noise grows (the outer, faint petals' Gaussians move by more than their spread
at σ = 2), so those inputs moved with the detector noise; a network trained on paper-lab
transits did better without them (docs/signal.md has the comparison). Every v4 input except
peak SNR and the fit-quality inputs is a linear functional of the samples over the core
divided by the core's area or peak, so its mean does not move with σ, and gain or a DC
offset leave it unchanged.

The shape and the durations are integrals of the samples over the core (linear in the data,
so white noise moves them only through their spread), and the core lies inside the detected
burst whenever G ≥ 10 × the detector's threshold, so neither the noise level nor the random
tails move it.

A model file declares the schema (name, version, slot count) it was trained on, and the
runtime refuses another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.fitter import GaussianFit

SCHEMA_NAME = "angvel.features"
SCHEMA_VERSION = 1
SCHEMA_VERSIONS = (1, 2, 3, 4)
SHAPE_POINTS = 32
#: Schema v3: the core is where the fitted pulse is at least this fraction of its peak.
CORE_FRACTION = 0.1
#: Schema v3: the burst is smoothed over 1/this of its core before the core is found. Noise
#: moves a threshold crossing's mean by ∝ (σ of the smoothed copy)², so a wider rect keeps the
#: core's edges put at high σ; 1/16 of the core still resolves its shape at the edges.
CORE_SMOOTHING_PER_CORE = 16


@dataclass(frozen=True)
class FeatureSchema:
    """Names, units and order of the feature vector for ``slots`` Gaussian slots (= 2|l|)
    and schema ``version`` (1 to 4; see the module docstring)."""

    slots: int = 8
    version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if not isinstance(self.slots, int) or self.slots < 1:
            raise ParameterError(f"feature schema slots must be a positive integer, got {self.slots!r}")
        if self.version not in SCHEMA_VERSIONS:
            raise ParameterError(f"feature schema version must be one of {SCHEMA_VERSIONS}, got {self.version!r}")

    @classmethod
    def from_id(cls, schema_id: str) -> "FeatureSchema":
        """The schema of an identifier such as ``angvel.features.v2/8``."""
        try:
            name, slots = schema_id.rsplit("/", 1)
            base, v = name.rsplit(".v", 1)
            if base != SCHEMA_NAME:
                raise ValueError(base)
            return cls(slots=int(slots), version=int(v))
        except ValueError:
            raise ParameterError(f"not a feature schema identifier: {schema_id!r}") from None

    @property
    def fixed_k(self) -> bool:
        """Whether the fit uses exactly 2|l| Gaussians (schema v3, v4) instead of the paper's
        noise-relative rule (v1, v2): pass it to ``fit_burst(..., fixed_k=...)``."""
        return self.version >= 3

    @property
    def id(self) -> str:
        """Identifier stored in model files, e.g. ``angvel.features.v1/8``."""
        return f"{SCHEMA_NAME}.v{self.version}/{self.slots}"

    @property
    def fields(self) -> list[tuple[str, str]]:
        """(name, unit) of each feature, in order."""
        k = self.slots
        if self.version >= 3:
            out = [("r2", "1"), ("max_error", "1 (of burst peak)"), ("rect_time", "s (core area / fitted peak)"),
                   ("duration_10_90", "s (10 %–90 % of the core area)")]
            if self.has_slots:
                out += [(f"amplitude_{i}", "1 (of largest)") for i in range(1, k + 1)]
                out += [(f"centre_offset_{i}", "s (after the core start)") for i in range(1, k + 1)]
                out += [(f"width_{i}", "s") for i in range(1, k + 1)]
            out += [("peak_snr", "1"), ("n_gaussians_first", "count")]
            out += [(f"shape_{i}", "1 (of the fitted peak)") for i in range(1, SHAPE_POINTS + 1)]
            out += [("log_core_duration", "ln s")]
            return out
        out = [("r2", "1"), ("max_error", "1 (of burst peak)"), ("rect_time", "s"), ("duration_10_90", "s")]
        out += [(f"amplitude_{i}", "1 (of largest)") for i in range(1, k + 1)]
        out += [(f"centre_offset_{i}", "s (after the earliest centre)") for i in range(2, k + 1)]
        out += [(f"width_{i}", "s") for i in range(1, k + 1)]
        out += [("peak_snr", "1"), ("n_gaussians_first", "count")]
        if self.version >= 2:
            out += [(f"shape_{i}", "1 (of the core's maximum)") for i in range(1, SHAPE_POINTS + 1)]
            out += [("log_core_duration", "ln s")]
        return out

    @property
    def has_slots(self) -> bool:
        """Whether the fitted Gaussians' parameters are inputs (v1–v3; not v4)."""
        return self.version <= 3

    @property
    def names(self) -> list[str]:
        """Feature names in order."""
        return [n for n, _ in self.fields]

    def __len__(self) -> int:
        if self.version >= 3:
            return (3 * self.slots if self.has_slots else 0) + 6 + SHAPE_POINTS + 1
        return 3 * self.slots + 5 + (SHAPE_POINTS + 1 if self.version >= 2 else 0)

    def as_dict(self) -> dict:
        """Schema description for model cards and result files."""
        return {"id": self.id, "name": SCHEMA_NAME, "version": self.version, "slots": self.slots,
                "fields": [{"name": n, "unit": u} for n, u in self.fields]}


def burst_shape(core: np.ndarray, points: int = SHAPE_POINTS) -> np.ndarray:
    """The core (baseline removed, V) smoothed over 1/points of its length, resampled to
    ``points`` values at equal steps and divided by the largest: shape features of schema v2.
    Raises ParameterError for a core of fewer than 2 samples or without a positive value."""
    y = np.asarray(core, dtype=np.float64)
    if y.size < 2 or not np.all(np.isfinite(y)):
        raise ParameterError(f"a burst core of {y.size} samples has no shape")
    w = max(1, y.size // points)
    if w > 1:
        y = np.convolve(y, np.ones(w) / w, mode="same")
    t = np.linspace(0.0, y.size - 1.0, points)
    v = np.interp(t, np.arange(y.size), y)
    top = float(v.max())
    if not top > 0:
        raise ParameterError("a burst core without any positive sample has no shape")
    return v / top


@dataclass(frozen=True)
class BurstCore:
    """The schema-v3 core of a burst, on the burst's own scale: the span where the smoothed
    burst (baseline removed) is at least ``fraction`` × its peak.

    start, stop: s after the first fitted sample (linearly interpolated crossings); peak: G,
    V above the baseline (vertex of a least-squares parabola through the smoothed burst
    around its maximum, which — unlike the largest smoothed sample — is not pushed up by
    noise); smoothing: the rect's width, samples (odd, ≈ the core / ``CORE_SMOOTHING_PER_CORE``).
    """

    start: float
    stop: float
    peak: float
    smoothing: int
    fraction: float = CORE_FRACTION

    @property
    def duration(self) -> float:
        """stop − start, s."""
        return self.stop - self.start


def _crossing(t: np.ndarray, g: np.ndarray, i_in: int, i_out: int, level: float) -> float:
    """Time where g crosses ``level`` between grid points i_out (below) and i_in (at or above)."""
    g_in, g_out = g[i_in], g[i_out]
    frac = (level - g_out) / (g_in - g_out) if g_in != g_out else 1.0
    return float(t[i_out] + frac * (t[i_in] - t[i_out]))


def _smoothed_core(y: np.ndarray, fs: float, w: int, fraction: float) -> BurstCore:
    ys = ndimage.uniform_filter1d(y, w, mode="nearest") if w > 1 else y
    i = int(np.argmax(ys))
    h = max(1, w)
    lo, hi = max(0, i - h), min(y.size, i + h + 1)
    peak = float(ys[i])
    if hi - lo >= 3:
        u = np.arange(lo, hi, dtype=np.float64) - i
        c2, c1, c0 = np.polyfit(u, ys[lo:hi], 2)
        if c2 < 0 and abs(c1 / (2 * c2)) <= h:
            peak = float(c0 - c1 * c1 / (4 * c2))
    if not peak > 0.0 or not math.isfinite(peak):
        raise ParameterError(f"the smoothed burst has no positive peak ({peak!r} V)")
    level = fraction * peak
    above = np.flatnonzero(ys >= level)
    if above.size == 0:  # the parabola's vertex above every sample and fraction = 1
        above = np.array([i])
    i0, i1 = int(above[0]), int(above[-1])
    t = np.arange(y.size, dtype=np.float64) / fs
    start = _crossing(t, ys, i0, i0 - 1, level) if i0 > 0 else 0.0
    stop = _crossing(t, ys, i1, i1 + 1, level) if i1 < y.size - 1 else float(t[-1])
    return BurstCore(start, stop, peak, w, fraction)


def burst_core(samples: np.ndarray, baseline: float, fs: float, fraction: float = CORE_FRACTION) -> BurstCore:
    """The schema-v3 core (:class:`BurstCore`) of ``samples`` (V, the burst with its tails) above
    ``baseline`` (V) at fs (Hz).

    The smoothing rect is 1/``CORE_SMOOTHING_PER_CORE`` of the core it finds: a first pass
    smooths over 1/16 of all the samples, a second over 1/16 of the first pass's core (so
    neither the noise nor the tails set it). Raises ParameterError for fewer than 3 samples,
    non-finite samples or no positive peak.
    """
    y = np.asarray(samples, dtype=np.float64) - baseline
    if y.size < 3 or not np.all(np.isfinite(y)):
        raise ParameterError(f"a burst of {y.size} samples (finite: {bool(np.all(np.isfinite(y)))}) has no core")
    first = _smoothed_core(y, fs, _odd_width(y.size / CORE_SMOOTHING_PER_CORE), fraction)
    return _smoothed_core(y, fs, _odd_width(first.duration * fs / CORE_SMOOTHING_PER_CORE), fraction)


def _odd_width(w: float) -> int:
    """The odd rect width (samples, ≥ 1) nearest to w: an odd rect is centred, so smoothing
    does not shift the core."""
    return max(1, 2 * int(round((w - 1.0) / 2.0)) + 1)


def _integral_at(t: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
    """∫_0^t of the linear interpolant of samples y (at i/fs), V·s, for times t in [0, (n−1)/fs]."""
    c = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]))]) / fs
    u = np.clip(np.asarray(t, dtype=np.float64) * fs, 0.0, y.size - 1.0)
    i = np.minimum(np.floor(u).astype(np.int64), y.size - 2)
    tau = u - i
    return c[i] + (y[i] * tau + 0.5 * (y[i + 1] - y[i]) * tau * tau) / fs


def _first_time_at(t: np.ndarray, f: np.ndarray, level: float) -> float:
    """First time the sampled cumulative area f (rising overall) reaches ``level``, interpolated."""
    i = int(np.argmax(f >= level))
    if i == 0:
        return float(t[0])
    return _crossing(t, f, i, i - 1, level)


def core_features(samples: np.ndarray, baseline: float, fs: float, points: int = SHAPE_POINTS) -> dict:
    """The data-derived inputs of schema v3 of ``samples`` (the burst with its tails, V, as
    fitted) above ``baseline`` (V). Returns the :class:`BurstCore` ("core"), rect_time = core
    area / G (s), duration_10_90 (s, between 10 % and 90 % of the core area) and shape
    (``points`` means of V − baseline over equal intervals of the core, divided by the mean
    over the whole core: they average 1). Raises ParameterError for a core shorter than one
    sample interval or without positive area.
    """
    core = burst_core(samples, baseline, fs)
    y = np.asarray(samples, dtype=np.float64) - baseline
    if not core.duration * fs >= 1.0:
        raise ParameterError(f"the burst core lasts {core.duration * fs:.3g} samples, less than one")
    edges = np.linspace(core.start, core.stop, points + 1)
    c_edges = _integral_at(edges, y, fs)
    area = float(c_edges[-1] - c_edges[0])
    if not area > 0.0:
        raise ParameterError(f"the burst core has no positive area ({area!r} V·s)")
    shape = np.diff(c_edges) / np.diff(edges) / (area / core.duration)
    inside = np.arange(math.floor(core.start * fs) + 1, math.ceil(core.stop * fs)) / fs
    grid = np.concatenate([[core.start], inside[(inside > core.start) & (inside < core.stop)], [core.stop]])
    cum = _integral_at(grid, y, fs) - c_edges[0]
    t10 = _first_time_at(grid, cum, 0.1 * area)
    t90 = _first_time_at(grid, cum, 0.9 * area)
    return {"core": core, "rect_time": area / core.peak, "duration_10_90": t90 - t10, "shape": shape}


def feature_vector(
    fit: GaussianFit,
    schema: FeatureSchema,
    core: np.ndarray | None = None,
    fs: float | None = None,
    samples: np.ndarray | None = None,
) -> np.ndarray:
    """The feature vector (float64, len(schema)) of an accepted fit.

    core: the detector's burst core with the baseline removed (V) and fs (Hz), needed by
    schema v2. samples: the burst with its tails exactly as fitted (V) and fs, needed by
    schema v3 (whose core is found on the burst's own scale, :func:`burst_core`). Raises ParameterError
    for a rejected fit, a fit with more Gaussians than slots, a missing input, or non-finite
    values (which a model must never see).
    """
    if not fit.accepted:
        raise ParameterError(f"no features for a rejected fit ({fit.reason})")
    k = schema.slots
    if fit.n_gaussians > k:
        raise ParameterError(f"fit has {fit.n_gaussians} Gaussians, more than the schema's {k} slots")
    if schema.version >= 3:
        return _feature_vector_v3(fit, schema, samples, fs)
    amp = np.zeros(k)
    off = np.zeros(k - 1)
    wid = np.zeros(k)
    a = np.asarray(fit.amplitude)
    largest = float(np.max(a)) if a.size and np.max(a) > 0 else float(np.max(np.abs(a)))
    amp[: a.size] = a / largest
    c = np.asarray(fit.centre)
    off[: max(c.size - 1, 0)] = c[1:] - c[0]
    wid[: a.size] = np.asarray(fit.width)
    parts = [[fit.r2, fit.max_error, fit.rect_time, fit.duration], amp, off, wid,
             [fit.peak_snr, float(fit.n_gaussians_first)]]
    if schema.version >= 2:
        if core is None or fs is None:
            raise ParameterError("feature schema v2 needs the burst core and fs")
        parts += [burst_shape(core), [np.log(np.asarray(core).size / fs)]]
    v = np.concatenate(parts)
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"non-finite feature values: {dict(zip(schema.names, v.tolist()))}")
    return v


def _feature_vector_v3(fit: GaussianFit, schema: FeatureSchema, samples: np.ndarray | None, fs: float | None) -> np.ndarray:
    """Schemas v3 and v4 (module docstring): inputs on the burst's own scale."""
    if samples is None or fs is None:
        raise ParameterError("feature schema v3 needs the fitted burst samples and fs")
    k = schema.slots
    cf = core_features(samples, fit.baseline, fs)
    amp = np.zeros(k)
    off = np.zeros(k)
    wid = np.zeros(k)
    a = np.asarray(fit.amplitude)
    largest = float(np.max(a)) if a.size and np.max(a) > 0 else float(np.max(np.abs(a)))
    amp[: a.size] = a / largest
    off[: a.size] = np.asarray(fit.centre) - cf["core"].start
    wid[: a.size] = np.asarray(fit.width)
    slots = [amp, off, wid] if schema.has_slots else []
    v = np.concatenate([
        [fit.r2, fit.max_error, cf["rect_time"], cf["duration_10_90"]], *slots,
        [fit.peak_snr, float(fit.n_gaussians_first)], cf["shape"], [math.log(cf["core"].duration)],
    ])
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"non-finite feature values: {dict(zip(schema.names, v.tolist()))}")
    return v
