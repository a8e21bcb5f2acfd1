"""Robust noise-floor estimates, tracked slowly over time.

The floor (baseline level, V) is the median and the noise σ (V) is 1.4826 × the median
absolute deviation of samples the detector found signal-free; the σ of each smoothed copy
of the signal is estimated the same way, so coloured (low-passed) noise is handled without
assuming whiteness. Estimates follow the signal with an exponential time constant, so a DC
drift or a gain change is followed without blinding the detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: MAD → σ for Gaussian noise.
MAD_TO_SIGMA = 1.482602218505602


def _median(x: np.ndarray) -> float:
    """np.median of a non-empty 1-D float array, to the bit, without its generic machinery (the
    detector takes six per frame): one partition about the middle element(s)."""
    n = x.size
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def robust_level_and_sigma(x: np.ndarray) -> tuple[float, float]:
    """(median, 1.4826·MAD) of ``x``; (0, 0) for an empty array."""
    if x.size == 0:
        return 0.0, 0.0
    med = _median(x)
    return med, MAD_TO_SIGMA * _median(np.abs(x - med))


@dataclass
class NoiseFloor:
    """The tracked noise state.

    level: baseline, V; sigma: σ of the raw samples, V; sigma_short, sigma_long: σ of the
    short- and long-rect smoothed signals, V; peak_abs: largest |sample − level| seen, V
    (sets a relative lower bound on σ so a noise-free signal needs no division by zero).
    """

    level: float
    sigma: float
    sigma_short: float
    sigma_long: float
    peak_abs: float = 0.0

    def floor_sigma(self) -> float:
        """A σ never below 1e-5 of the largest excursion seen (100 dB): what a noise-free signal is thresholded against."""
        return 1e-5 * max(self.peak_abs, 1e-300)

    def threshold_short(self, k: float, w: int) -> float:
        """Threshold for the short-smoothed signal (rect of w samples), V: level + k·σ_short.

        σ_short is never taken below σ/√w, the white-noise value: a smoothed copy's σ measured
        over a short stretch has few independent values and comes out too small.
        """
        return self.level + k * max(self.sigma_short, self.sigma / math.sqrt(w), self.floor_sigma())

    def threshold_long(self, k: float, w: int) -> float:
        """Threshold for the long-smoothed signal (rect of w samples), V: level + k·σ_long
        (never below σ/√w, as for :meth:`threshold_short`)."""
        return self.level + k * max(self.sigma_long, self.sigma / math.sqrt(w), self.floor_sigma())

    def sigma_of(self, which: str, w: int) -> float:
        """The effective σ (V) of the "short" or "long" smoothed copy of rect width w."""
        s = self.sigma_short if which == "short" else self.sigma_long
        return max(s, self.sigma / math.sqrt(w), self.floor_sigma())

    def update(
        self, raw: np.ndarray, short: np.ndarray, long: np.ndarray, n_span: int, tau_samples: float
    ) -> None:
        """Blend in estimates from quiet samples covering ``n_span`` samples of stream time."""
        w = 1.0 - math.exp(-n_span / tau_samples)
        level, sigma = robust_level_and_sigma(raw)
        _, s_short = robust_level_and_sigma(short)
        _, s_long = robust_level_and_sigma(long)
        self.level += w * (level - self.level)
        self.sigma += w * (sigma - self.sigma)
        self.sigma_short += w * (s_short - self.sigma_short)
        self.sigma_long += w * (s_long - self.sigma_long)
