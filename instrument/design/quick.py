"""The quick model of a beam-design study: Ω from the burst's shape, without Gaussian fits.

A fitted model (dataset of multi-Gaussian fits → network → held-out evaluation, ``angvel
model build``) costs tens of minutes per probe. To rank many probes cheaply, the quick budget
regresses log|Ω| on features read straight off the noisy burst, and classifies the direction
of rotation from the same features:

- the burst core: the samples from the first to the last whose noiseless collected power is
  at least :data:`CORE_LEVEL` of the transit's peak (the truth tells where the burst is; the
  live detector is not run — a probe's ranking does not depend on it);
- its duration, log(n / f_s);
- its shape: the core resampled to :data:`SHAPE_POINTS` points over its duration, divided by
  its largest value (the time order is kept, so a probe that can tell cw from ccw can show it);
- its spectrum: the power of the mean-removed core in :data:`BANDS` log-spaced bands from
  :data:`BAND_LOW_HZ` to f_s/2, as fractions of the total (log).

The regressor and the classifier are scikit-learn's histogram gradient-boosting models (the
``design`` extra), seeded, so that a study repeats bit for bit on the same machine and thread
count. The quick model's σ/Ω is what such a model reaches, not what the burst holds (the
information limit says that) nor what a fitted model reaches; it ranks probes by the same rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError

#: Fraction of a transit's peak collected power that bounds its core.
CORE_LEVEL = 0.02
#: Points of the resampled burst shape.
SHAPE_POINTS = 64
#: Log-spaced spectral bands of the burst.
BANDS = 24
#: Lowest band edge, Hz.
BAND_LOW_HZ = 100.0


@dataclass(frozen=True, eq=False)
class BurstSet:
    """Simulated bursts of one probe, as the quick model sees them.

    features: (n, F) float64; omega: the true Ω of each, rad/s (signed); pattern: which pattern
    of a multiplexed probe each burst was seen under (0 for a single probe); n_core: samples of
    each core. Bursts with no core (an orbit whose peak never reaches the beam) are left out.
    """

    features: np.ndarray
    omega: np.ndarray
    pattern: np.ndarray
    n_core: np.ndarray

    def __len__(self) -> int:
        return int(self.omega.size)


def burst_features(signal: np.ndarray, fs: float, offset: float = 0.0) -> np.ndarray:
    """The quick features of one burst core ``signal`` (V) sampled at ``fs`` Hz, with the
    detector's baseline ``offset`` (V) removed (module docstring). Raises ParameterError for a
    core of fewer than 4 samples or a non-positive fs."""
    v = np.asarray(signal, dtype=np.float64) - offset
    n = v.size
    if n < 4:
        raise ParameterError(f"a burst core needs at least 4 samples, got {n}")
    if not (math.isfinite(fs) and fs > 0):
        raise ParameterError(f"fs must be > 0 Hz, got {fs!r}")
    top = float(np.max(np.abs(v))) or 1.0
    shape = np.interp(np.linspace(0.0, n - 1.0, SHAPE_POINTS), np.arange(n, dtype=np.float64), v) / top
    spec = np.abs(np.fft.rfft(v - v.mean())) ** 2
    freq = np.fft.rfftfreq(n, 1.0 / fs)
    edges = np.geomspace(BAND_LOW_HZ, fs / 2, BANDS + 1)
    idx = np.clip(np.searchsorted(edges, freq, side="right") - 1, 0, BANDS - 1)
    bands = np.bincount(idx[freq >= BAND_LOW_HZ], weights=spec[freq >= BAND_LOW_HZ], minlength=BANDS)
    total = float(bands.sum()) or 1.0
    return np.concatenate([[math.log(n / fs)], shape, np.log(bands / total + 1e-12)])


def core_span(power: np.ndarray) -> tuple[int, int] | None:
    """[a, b) of the samples from the first to the last at or above :data:`CORE_LEVEL` × the
    peak of ``power``; None when the power has no positive peak or the core is shorter than 4."""
    peak = float(np.max(power)) if power.size else 0.0
    if not peak > 0:
        return None
    above = np.flatnonzero(power >= CORE_LEVEL * peak)
    a, b = int(above[0]), int(above[-1]) + 1
    return (a, b) if b - a >= 4 else None


@dataclass(frozen=True)
class QuickReport:
    """The quick model on held-out bursts: average_relative_50_800 — the Fig. 5 average of the
    per-bin std of |Ω̂| over the bin centre (paper Sec. 5); median_relative_error of |Ω̂|;
    bias_50_800 — the mean of (|Ω̂| − |Ω|)/|Ω| over 50–800 rad/s; direction_accuracy — the
    fraction of held-out bursts whose sense of rotation the classifier gets right (0.5 is
    chance; None when the training set has one direction only); n_train, n_heldout; bins: the
    Fig. 5 bins (the evaluate module's)."""

    average_relative_50_800: float | None
    median_relative_error: float | None
    bias_50_800: float | None
    direction_accuracy: float | None
    n_train: int
    n_heldout: int
    bins: list

    def to_json(self) -> dict:
        """As a JSON-ready dict."""
        return {"average_relative_50_800": self.average_relative_50_800,
                "median_relative_error": self.median_relative_error, "bias_50_800": self.bias_50_800,
                "direction_accuracy": self.direction_accuracy, "n_train": self.n_train,
                "n_heldout": self.n_heldout, "bins": self.bins}


def _inputs(s: BurstSet, n_patterns: int) -> np.ndarray:
    if n_patterns <= 1:
        return s.features
    return np.column_stack([s.features, np.eye(n_patterns)[s.pattern]])


def fit_and_evaluate(train: BurstSet, heldout: BurstSet, seed: int, n_patterns: int = 1) -> QuickReport:
    """Train the quick regressor (log|Ω|) and direction classifier on ``train`` with ``seed``
    and evaluate them on ``heldout``; a multiplexed probe's pattern index is an input (the
    instrument knows which pattern it showed). Raises ParameterError for fewer than 20
    training or 2 held-out bursts, and ModelError without scikit-learn (the ``design`` extra)."""
    try:
        from sklearn.ensemble import HistGradientBoostingClassifier, HistGradientBoostingRegressor
    except ImportError as exc:  # pragma: no cover - the design extra is installed with the tests
        from angvel.instrument.regress.errors import ModelError

        raise ModelError("the quick model needs scikit-learn: pip install 'angvel[design]'") from exc
    from angvel.instrument.regress.evaluate import fig5_metrics

    if len(train) < 20 or len(heldout) < 2:
        raise ParameterError(f"the quick model needs >= 20 training and >= 2 held-out bursts, got "
                             f"{len(train)} and {len(heldout)}")
    X, Xh = _inputs(train, n_patterns), _inputs(heldout, n_patterns)
    reg = HistGradientBoostingRegressor(max_iter=300, learning_rate=0.08, random_state=seed,
                                        early_stopping=False)
    reg.fit(X, np.log(np.abs(train.omega)))
    pred = np.exp(reg.predict(Xh))
    true = np.abs(heldout.omega)
    m = fig5_metrics(pred, np.zeros_like(pred), true)
    mid = (true >= 50.0) & (true <= 800.0)
    bias = float(np.mean((pred[mid] - true[mid]) / true[mid])) if mid.any() else None
    accuracy = None
    sense = np.sign(train.omega)
    if np.unique(sense).size == 2:
        clf = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.08, random_state=seed,
                                             early_stopping=False)
        clf.fit(X, sense)
        accuracy = float(np.mean(clf.predict(Xh) == np.sign(heldout.omega)))
    bins = [{k: v for k, v in b.items() if k not in ("mean_sigma", "coverage")} for b in m["bins"]]
    return QuickReport(m["average_relative_uncertainty_50_800"], m["median_relative_error"], bias, accuracy,
                       len(train), len(heldout), bins)
