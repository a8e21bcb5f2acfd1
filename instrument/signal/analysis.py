"""Detect → fit → features: the one code path that live data, recordings and simulated
streams go through (DESIGN.md, "Data flow"). The regressor stage is added by
:mod:`angvel.instrument.regress` when a model is given."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.detector import Burst, DetectorSettings
from angvel.instrument.signal.features import FeatureSchema, feature_vector
from angvel.instrument.signal.fitter import GaussianFit, fit_burst
from angvel.instrument.signal.presets import FitPreset

if TYPE_CHECKING:
    from angvel.instrument.scheduler import WorkPool


@dataclass(frozen=True, eq=False)
class BurstResult:
    """A detected burst and what the fitter made of it.

    accepted / reason: the detector's or the fitter's verdict; fit: the first
    parameterization (None when the detector rejected the burst); features: its feature
    vector, or None; reparam_features: feature vectors of the further parameterizations
    (different random tails) that were accepted.
    """

    burst: Burst
    fit: GaussianFit | None
    features: np.ndarray | None
    reparam_features: tuple[np.ndarray, ...] = ()

    @property
    def accepted(self) -> bool:
        return self.features is not None

    @property
    def reason(self) -> str:
        if self.burst.reason:
            return self.burst.reason
        return self.fit.reason if self.fit is not None else ""

    def to_json(self, fs: float) -> dict:
        """One JSON-ready record (sample indices, verdict, fit parameters, features)."""
        b, f = self.burst, self.fit
        rec: dict = {
            "start": b.start,
            "stop": b.stop,
            "core_start": b.core_start,
            "core_stop": b.core_stop,
            "t_start_s": b.start / fs,
            "accepted": self.accepted,
            "reason": self.reason,
            "noise_level": b.noise_level,
            "noise_sigma": b.noise_sigma,
            "n_gaussians": f.n_gaussians if f else 0,
            "r2": f.r2 if f else None,
        }
        if f is not None and f.n_gaussians:
            rec["fit"] = {
                "offset_V": f.offset,
                "amplitude_V": f.amplitude.tolist(),
                "centre_s": f.centre.tolist(),
                "width_s": f.width.tolist(),
                "peak_snr": f.peak_snr,
                "converged_to_noise": f.converged_to_noise,
                "nfev": f.nfev,
            }
        rec["features"] = self.features.tolist() if self.features is not None else None
        if self.reparam_features:
            rec["features_reparam"] = [v.tolist() for v in self.reparam_features]
        return rec


def parameterize(
    samples: np.ndarray, burst: Burst, fs: float, schema: FeatureSchema, preset: FitPreset
) -> tuple[GaussianFit, np.ndarray | None]:
    """Fit ``samples`` (``burst`` with some tails, V) and build its feature vector in ``schema``.

    The fit follows the schema (v3: a fixed K = 2|l|, ``schema.fixed_k``). Returns (fit,
    features); features is None for a rejected fit, and a fit whose features cannot be made
    comes back rejected with the reason (never a NaN feature).
    """
    fit = fit_burst(samples, fs, burst.noise_level, burst.noise_sigma, schema.slots, preset, fixed_k=schema.fixed_k)
    if not fit.accepted:
        return fit, None
    try:
        feats = feature_vector(fit, schema, burst.core - burst.noise_level, fs, samples=samples)
    except ParameterError as exc:
        return replace(fit, accepted=False, reason=f"non-finite features ({exc})"), None
    return fit, feats


def analyze_burst(burst: Burst, fs: float, schema: FeatureSchema, preset: FitPreset, seed: int = 0) -> BurstResult:
    """Fit one detected burst (with ``preset.n_reparam`` parameterizations) and build features.

    Extra parameterizations draw their tails from a generator seeded by (seed, core start),
    so the result is reproducible.
    """
    if not burst.ok:
        return BurstResult(burst, None, None)
    fit, feats = parameterize(burst.samples, burst, fs, schema, preset)
    extra = []
    if preset.n_reparam > 1:
        rng = np.random.default_rng([seed, burst.core_start, 1])
        for _ in range(preset.n_reparam - 1):
            _, _, samples = burst.with_tails(rng)
            _, f2 = parameterize(samples, burst, fs, schema, preset)
            if f2 is not None:  # a parameterization without features is simply not counted
                extra.append(f2)
    return BurstResult(burst, fit, feats, tuple(extra))


def check_signal(signal: np.ndarray, fs: float) -> tuple[np.ndarray, float]:
    """Validate a 1-D signal and its sample rate; returns (float64 view, fs).

    Raises ParameterError naming the bad shape or value.
    """
    if not isinstance(fs, (int, float)) or isinstance(fs, bool) or not math.isfinite(fs) or fs <= 0:
        raise ParameterError(f"fs must be a finite sample rate > 0 Hz, got {fs!r}")
    x = np.asarray(signal)
    if x.ndim != 1:
        raise ParameterError(f"signal must be a 1-D array of samples, got shape {x.shape}")
    if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
        raise ParameterError(f"signal must hold real numbers, got dtype {x.dtype}")
    return x.astype(np.float64, copy=False), float(fs)


def analyze_signal(
    signal: np.ndarray,
    settings: DetectorSettings,
    schema: FeatureSchema,
    preset: FitPreset,
    chunk: int = 1 << 18,
    progress: Callable[[int], None] | None = None,
    pool: "WorkPool | None" = None,
) -> Iterator[BurstResult]:
    """Detect and parameterize every burst of a whole signal (1-D, V, sampled at
    ``settings.fs`` Hz; a memory-mapped array is read ``chunk`` samples at a time), in order
    of time.

    The signal is streamed through one :class:`~angvel.instrument.signal.detector.BurstDetector` in chunks (results are identical to
    one batch call); ``progress`` is called with the number of samples of each chunk once its
    bursts are yielded. pool: an open :class:`~angvel.instrument.scheduler.WorkPool` to fit on
    (:func:`angvel.instrument.signal.batch.analyze_blocks`: the same results in the same
    order; default: in this process). Raises ParameterError for a signal that is not 1-D real
    numbers, or a bad ``fs``.
    """
    from angvel.instrument.signal.batch import analyze_blocks, signal_blocks

    x, fs = check_signal(signal, settings.fs)
    yield from analyze_blocks(signal_blocks(x, chunk), settings, schema, preset, pool, progress=progress)


@dataclass
class AnalysisSummary:
    """Counts over a set of results."""

    n_bursts: int = 0
    n_accepted: int = 0
    reasons: dict | None = None

    def add(self, results: Iterable[BurstResult]) -> "AnalysisSummary":
        reasons = self.reasons if self.reasons is not None else {}
        for r in results:
            self.n_bursts += 1
            if r.accepted:
                self.n_accepted += 1
            else:
                reasons[r.reason] = reasons.get(r.reason, 0) + 1
        self.reasons = reasons
        return self

    @property
    def acceptance(self) -> float:
        """Accepted fraction of detected bursts (0 when none were detected)."""
        return self.n_accepted / self.n_bursts if self.n_bursts else 0.0
