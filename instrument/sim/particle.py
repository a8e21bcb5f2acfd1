"""The scattering particle as a blur kernel (paper Eq. 1).

The particle is a top-hat mirror g of radius r facing the detector: the light it returns is
the beam intensity integrated over its disc, (g * I)(x, y). On a pixel grid the disc is a
kernel of per-pixel weights in px²:

- ``"area"`` (default): the fraction of each pixel covered by the disc (so the kernel sums
  to ≈ πr², and r < 1 px still gives a continuous, non-zero signal);
- ``"binary"``: 1 for pixels whose centre lies within r, as a disc drawn on a DMD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from angvel.instrument.checks import positive_float
from angvel.instrument.errors import ParameterError

KERNEL_MODES = ("area", "binary")

#: Sub-samples per pixel side used to measure the disc's coverage of edge pixels.
_COVERAGE_SUBSAMPLES = 64


@dataclass(frozen=True)
class Particle:
    """A top-hat disc particle. radius: r, px (> 0); kernel: "area" or "binary"."""

    radius: float = 20.0
    kernel: str = "area"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", positive_float("particle.radius", self.radius))
        if self.kernel not in KERNEL_MODES:
            raise ParameterError(
                f"particle.kernel must be one of {KERNEL_MODES}, got {self.kernel!r}"
            )

    def cache_key(self) -> tuple:
        """Hashable identity of the kernel this particle produces."""
        return (self.radius, self.kernel)


def disc_kernel(radius: float, mode: str = "area") -> np.ndarray:
    """Weights (px²) of a disc of radius ``radius`` px centred on the middle pixel.

    Returns a square array of odd side. Raises ParameterError for a radius ≤ 0 or an
    unknown mode.
    """
    particle = Particle(radius, mode)
    r = particle.radius
    half = int(math.ceil(r)) + 1
    offs = np.arange(-half, half + 1, dtype=np.float64)
    dy, dx = np.meshgrid(offs, offs, indexing="ij")
    if mode == "binary":
        return (dx * dx + dy * dy <= r * r).astype(np.float64)
    # Pixel [dy, dx] spans [d - 1/2, d + 1/2]; its nearest and farthest points to the centre
    # decide whether it is fully inside, fully outside, or cut by the rim.
    near = np.hypot(np.maximum(np.abs(dx) - 0.5, 0), np.maximum(np.abs(dy) - 0.5, 0))
    far = np.hypot(np.abs(dx) + 0.5, np.abs(dy) + 0.5)
    weights = np.where(far <= r, 1.0, 0.0)
    edge = np.argwhere((near < r) & (far > r))
    n = _COVERAGE_SUBSAMPLES
    sub = (np.arange(n) + 0.5) / n - 0.5
    sy, sx = np.meshgrid(sub, sub, indexing="ij")
    for i, j in edge:
        px = dx[i, j] + sx
        py = dy[i, j] + sy
        weights[i, j] = np.count_nonzero(px * px + py * py <= r * r) / (n * n)
    return weights


def blur_by_disc(intensity: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The blurred field (g * I) on the same grid as ``intensity`` (FFT convolution, Eq. 1).

    intensity: 2-D relative intensity; outside the array the intensity is taken as 0.
    kernel: disc weights from :func:`disc_kernel` (odd side). Units: px² × relative intensity.
    FFT round-off can leave values of order 1e-16 × peak below zero where the field is
    dark; those are set to 0 because the true field there is non-negative.
    """
    if kernel.ndim != 2 or kernel.shape[0] % 2 == 0 or kernel.shape[0] != kernel.shape[1]:
        raise ParameterError(f"kernel must be square with an odd side, got shape {kernel.shape}")
    out = signal.fftconvolve(intensity, kernel, mode="same")
    np.maximum(out, 0.0, out=out)
    return out


def blur_by_disc_naive(
    intensity: np.ndarray, kernel: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """Brute-force Σ over the disc of ``intensity`` at the pixels ``(rows[k], cols[k])``.

    The reference for :func:`blur_by_disc` in tests and benchmarks: a plain per-pixel sum.
    """
    h, w = intensity.shape
    half = kernel.shape[0] // 2
    out = np.empty(len(rows), dtype=np.float64)
    for k, (r0, c0) in enumerate(zip(rows, cols)):
        total = 0.0
        for i in range(-half, half + 1):
            rr = r0 + i
            if rr < 0 or rr >= h:
                continue
            for j in range(-half, half + 1):
                cc = c0 + j
                wgt = kernel[i + half, j + half]
                if wgt == 0.0 or cc < 0 or cc >= w:
                    continue
                total += wgt * intensity[rr, cc]
        out[k] = total
    return out
