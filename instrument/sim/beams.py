"""Probe beams: transverse intensity patterns at the beam waist, normalized to peak 1.

All beams are evaluated in the beam frame (x right, y up, px, origin on the beam axis).

- :class:`PetalBeam` — conjugate Laguerre–Gauss superposition, I ∝ |LG_p^l + LG_p^−l|²,
  which has 2|l| petals (paper Sec. 2, Fig. 2 background). Petals lie at φ = kπ/|l|.
- :class:`RingBeam` — a single LG_p^l mode, I ∝ |LG_p^l|² (for p = 0 a ring of radius
  w0·sqrt(|l|/2)).
- :class:`FringeBeam` — the LDV probe of two crossed plane waves (paper Fig. 1a): cos² fringes
  of spacing d under a Gaussian envelope of waist w0.
- :class:`ImageBeam` — a beam given as an image (e.g. a measured profile), bilinearly interpolated.

The LG radial profile is computed in the log domain so that large |l| and large ρ/w0 neither
overflow nor produce NaN.
"""

from __future__ import annotations

import abc
import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, special

from angvel.instrument.checks import finite_float, integer, positive_float
from angvel.instrument.errors import ParameterError

#: Relative intensity below which a beam is taken to be dark when sizing a grid.
DARK_LEVEL = 1e-12


class Beam(abc.ABC):
    """A transverse intensity pattern I(x, y), peak-normalized (max over the plane is 1)."""

    @abc.abstractmethod
    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Relative intensity at beam-frame points ``(x, y)`` (px), float64 in [0, 1]."""

    @abc.abstractmethod
    def extent(self) -> float:
        """Radius in px beyond which the intensity is below :data:`DARK_LEVEL` of its peak."""

    @abc.abstractmethod
    def cache_key(self) -> tuple:
        """A hashable key that identifies this beam's pattern exactly (for field caches)."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The beam's parameters as a plain dict (the scene file's ``[beam]`` table)."""


def _check_l(l: object) -> int:
    value = integer("beam.l", l)
    if value == 0:
        raise ParameterError("beam.l must be a non-zero integer, got 0")
    return value


def _check_p(p: object) -> int:
    value = integer("beam.p", p)
    if value < 0:
        raise ParameterError(f"beam.p must be >= 0, got {value}")
    return value


def lg_log_radial_intensity(s: np.ndarray, l: int, p: int) -> np.ndarray:
    """log |u(s)|² of the LG_p^l radial profile as a function of s = 2ρ²/w0².

    |u|² = s^|l| · [L_p^|l|(s)]² · e^(−s) (Laguerre–Gauss at the waist, unnormalized).
    Returns −inf at zeros of the profile (the axis for l ≠ 0, radial nodes for p > 0).
    """
    s = np.asarray(s, dtype=np.float64)
    al = abs(l)
    with np.errstate(divide="ignore"):
        log_s = np.log(s)
        lag = special.eval_genlaguerre(p, al, s)
        log_lag2 = 2.0 * np.log(np.abs(lag))
    out = al * log_s + log_lag2 - s
    return np.where(np.isnan(out), -np.inf, out)


def _log_peak(l: int, p: int) -> tuple[float, float]:
    """(s at the brightest ring, log |u|² there) of the LG_p^l radial profile."""
    al = abs(l)
    if p == 0:
        return float(al), al * math.log(al) - al
    # The outermost ring is not always the brightest: scan all rings, then refine.
    s_max = 4.0 * (2 * p + al + 1) + 50.0
    s = np.linspace(0.0, s_max, 20001)
    f = lg_log_radial_intensity(s, l, p)
    i = int(np.argmax(f))
    lo, hi = s[max(i - 1, 0)], s[min(i + 1, s.size - 1)]
    res = optimize.minimize_scalar(
        lambda v: -float(lg_log_radial_intensity(np.array([v]), l, p)[0]),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12},
    )
    return float(res.x), -float(res.fun)


def _lg_extent(l: int, p: int, w0: float) -> float:
    """Radius (px) beyond the outermost ring where the LG profile falls below DARK_LEVEL."""
    s_peak, log_peak = _log_peak(l, p)
    target = log_peak + math.log(DARK_LEVEL)
    s_hi = max(s_peak, float(2 * p + abs(l) + 1))
    while float(lg_log_radial_intensity(np.array([s_hi]), l, p)[0]) > target:
        s_hi *= 1.5
    s_lo = float(2 * p + abs(l) + 1)  # beyond the last node the profile decays monotonically
    s_root = optimize.brentq(
        lambda v: float(lg_log_radial_intensity(np.array([v]), l, p)[0]) - target,
        min(s_lo, s_hi * 0.999),
        s_hi,
    )
    return w0 * math.sqrt(s_root / 2.0)


@dataclass(frozen=True)
class _LGBase(Beam):
    l: int
    p: int = 0
    w0: float = 93.84

    def __post_init__(self) -> None:
        object.__setattr__(self, "l", _check_l(self.l))
        object.__setattr__(self, "p", _check_p(self.p))
        object.__setattr__(self, "w0", positive_float("beam.w0", self.w0))

    def _radial(self, rho2: np.ndarray) -> np.ndarray:
        """Peak-normalized radial intensity at squared radius rho2 (px²)."""
        s = 2.0 * rho2 / (self.w0 * self.w0)
        _, log_peak = _log_peak(self.l, self.p)
        return np.exp(lg_log_radial_intensity(s, self.l, self.p) - log_peak)

    def extent(self) -> float:
        return _lg_extent(self.l, self.p, self.w0)

    @property
    def ring_radius(self) -> float:
        """Radius of the brightest ring, px (w0·sqrt(|l|/2) for p = 0)."""
        s_peak, _ = _log_peak(self.l, self.p)
        return self.w0 * math.sqrt(s_peak / 2.0)

    @property
    def petal_radius(self) -> float:
        """r_p = w0·sqrt((|l|+1)/2), px: the beam's half-width used to bound orbits (Sec. 2)."""
        return self.w0 * math.sqrt((abs(self.l) + 1) / 2.0)


@dataclass(frozen=True)
class PetalBeam(_LGBase):
    """Conjugate LG superposition, I ∝ |LG_p^l + e^{iα} LG_p^−l|² = 4|u(ρ)|² cos²(lφ − α/2).

    l: azimuthal index (non-zero integer; the sign is irrelevant), p: radial index ≥ 0,
    w0: waist, px; phase α: relative phase of the two beams, rad (it rotates the pattern
    by α/(2l)). With α = 0 the 2|l| petals are centred at φ = kπ/|l|. Peak-normalized to 1.
    """

    phase: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "phase", finite_float("beam.phase", self.phase))

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        phi = np.arctan2(y, x)
        return self._radial(x * x + y * y) * np.cos(abs(self.l) * phi - 0.5 * self.phase) ** 2

    def cache_key(self) -> tuple:
        return ("petal", abs(self.l), self.p, self.w0, self.phase % (2 * math.pi))

    def describe(self) -> dict:
        return {"kind": "petal", "l": self.l, "p": self.p, "w0": self.w0, "phase": self.phase}


@dataclass(frozen=True)
class RingBeam(_LGBase):
    """A single LG_p^l mode, I ∝ |LG_p^l|² (azimuthally uniform). Peak-normalized to 1.

    l: non-zero integer, p ≥ 0, w0: px.
    """

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return self._radial(x * x + y * y)

    def cache_key(self) -> tuple:
        return ("ring", abs(self.l), self.p, self.w0)

    def describe(self) -> dict:
        return {"kind": "ring", "l": self.l, "p": self.p, "w0": self.w0}


@dataclass(frozen=True)
class FringeBeam(Beam):
    """LDV probe: two crossed plane waves under a Gaussian envelope (paper Fig. 1a).

    I = exp(−2ρ²/w0²) · cos²(π u / d), u = x cos α + y sin α.
    fringe_spacing d: px (for crossing angle θ and wavelength λ, d = λ / (2 sin(θ/2)));
    angle α: rad, direction of the fringe normal; w0: envelope waist, px; gaussians: how many
    Gaussians the burst fit may use (a fringe probe has no l to take it from).
    """

    fringe_spacing: float
    angle: float = 0.0
    w0: float = 93.84
    gaussians: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "fringe_spacing", positive_float("beam.fringe_spacing", self.fringe_spacing)
        )
        object.__setattr__(self, "angle", finite_float("beam.angle", self.angle))
        object.__setattr__(self, "w0", positive_float("beam.w0", self.w0))
        if self.gaussians is not None:
            g = integer("beam.gaussians", self.gaussians)
            if g < 1:
                raise ParameterError(f"beam.gaussians must be >= 1, got {g}")
            object.__setattr__(self, "gaussians", g)

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        u = x * math.cos(self.angle) + y * math.sin(self.angle)
        envelope = np.exp(-2.0 * (x * x + y * y) / (self.w0 * self.w0))
        return envelope * np.cos(math.pi * u / self.fringe_spacing) ** 2

    def extent(self) -> float:
        return self.w0 * math.sqrt(-math.log(DARK_LEVEL) / 2.0)

    def cache_key(self) -> tuple:
        return ("fringe", self.fringe_spacing, self.angle, self.w0)

    def describe(self) -> dict:
        d: dict = {
            "kind": "fringe",
            "fringe_spacing": self.fringe_spacing,
            "angle": self.angle,
            "w0": self.w0,
        }
        if self.gaussians is not None:
            d["gaussians"] = self.gaussians
        return d


@dataclass(frozen=True, eq=False)
class ImageBeam(Beam):
    """A beam given as an image, e.g. a measured profile.

    image: 2-D array of non-negative finite intensities, indexed [row, col] with row 0 at
    the top; scale: simulation px per image pixel; the beam axis is at the image centre.
    Values are bilinearly interpolated and divided by the image maximum; outside the image
    the intensity is 0. gaussians: how many Gaussians the burst fit may use (an image has no
    l to take it from); petal_radius: r_p, px, the half-width that bounds training orbits as
    for an LG beam (Sec. 2), when the image is of one. Raises ParameterError for a non-2-D,
    negative, non-finite or all-zero image, gaussians < 1 or petal_radius <= 0.
    """

    image: np.ndarray
    scale: float = 1.0
    source: str = "<array>"
    gaussians: int | None = None
    petal_radius: float | None = None
    _digest: str = field(init=False, repr=False)

    def __post_init__(self) -> None:
        img = np.array(self.image, dtype=np.float64, copy=True)
        if img.ndim != 2 or min(img.shape) < 2:
            raise ParameterError(f"beam image must be a 2-D array of at least 2x2, got shape {img.shape}")
        if not np.all(np.isfinite(img)):
            raise ParameterError(f"beam image {self.source} contains non-finite values")
        if img.min() < 0:
            raise ParameterError(f"beam image {self.source} has negative intensity {img.min()!r}")
        peak = img.max()
        if peak <= 0:
            raise ParameterError(f"beam image {self.source} is all zero")
        img /= peak
        img.setflags(write=False)
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "scale", positive_float("beam.scale", self.scale))
        if self.gaussians is not None:
            g = integer("beam.gaussians", self.gaussians)
            if g < 1:
                raise ParameterError(f"beam.gaussians must be >= 1, got {g}")
            object.__setattr__(self, "gaussians", g)
        if self.petal_radius is not None:
            object.__setattr__(self, "petal_radius", positive_float("beam.petal_radius", self.petal_radius))
        digest = hashlib.sha256(img.tobytes() + repr(img.shape).encode()).hexdigest()
        object.__setattr__(self, "_digest", digest)

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        h, w = self.image.shape
        col = np.asarray(x, dtype=np.float64) / self.scale + (w - 1) / 2.0
        row = (h - 1) / 2.0 - np.asarray(y, dtype=np.float64) / self.scale
        inside = (col >= 0) & (col <= w - 1) & (row >= 0) & (row <= h - 1)
        c = np.clip(col, 0, w - 1)
        r = np.clip(row, 0, h - 1)
        j = np.minimum(np.floor(c).astype(np.intp), w - 2)
        i = np.minimum(np.floor(r).astype(np.intp), h - 2)
        fx = c - j
        fy = r - i
        im = self.image
        val = (
            im[i, j] * (1 - fx) * (1 - fy)
            + im[i, j + 1] * fx * (1 - fy)
            + im[i + 1, j] * (1 - fx) * fy
            + im[i + 1, j + 1] * fx * fy
        )
        return np.where(inside, val, 0.0)

    def extent(self) -> float:
        h, w = self.image.shape
        return self.scale * 0.5 * math.hypot(w, h)

    def cache_key(self) -> tuple:
        return ("image", self._digest, self.scale)

    def describe(self) -> dict:
        d: dict = {"kind": "image", "path": self.source, "scale": self.scale}
        if self.gaussians is not None:
            d["gaussians"] = self.gaussians
        if self.petal_radius is not None:
            d["petal_radius"] = self.petal_radius
        return d

    def __hash__(self) -> int:
        return hash(self.cache_key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ImageBeam) and other.cache_key() == self.cache_key()
