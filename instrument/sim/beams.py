"""Probe beams: transverse intensity patterns at the beam waist, normalized to peak 1.

All beams are evaluated in the beam frame (x right, y up, px, origin on the beam axis).

- :class:`PetalBeam` — conjugate Laguerre–Gauss superposition, I ∝ |LG_p^l + LG_p^−l|²,
  which has 2|l| petals (paper Sec. 2, Fig. 2 background). Petals lie at φ = kπ/|l|.
- :class:`RingBeam` — a single LG_p^l mode, I ∝ |LG_p^l|² (for p = 0 a ring of radius
  w0·sqrt(|l|/2)).
- :class:`FringeBeam` — the LDV probe of two crossed plane waves (paper Fig. 1a): cos² fringes
  of spacing d under a Gaussian envelope of waist w0.
- :class:`ImageBeam` — a beam given as an image (e.g. a measured profile), bilinearly interpolated.
- :class:`SuperpositionBeam` — an unequal-weight coherent superposition of LG modes of one waist,
  I ∝ |Σ_k a_k e^{iα_k} LG_{p_k}^{l_k}|², e.g. an asymmetric probe (paper Sec. 5, end; Sec. 7).
- :class:`RandomPhaseBeam` — the far field (Fourier plane of a lens) of a seeded, smooth random
  phase shown on the SLM: a speckle probe, the "known but random structure of light" of Sec. 7.

The LG radial profile is computed in the log domain so that large |l| and large ρ/w0 neither
overflow nor produce NaN.
"""

from __future__ import annotations

import abc
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.fft
from scipy import ndimage, optimize, special

from angvel.instrument.checks import finite_float, integer, nonnegative_float, positive_float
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


def _check_gaussians(g: object) -> int:
    """A beam's ``gaussians`` (how many Gaussians the burst fit may use): an integer >= 1.
    Raises ParameterError naming the value otherwise."""
    value = integer("beam.gaussians", g)
    if value < 1:
        raise ParameterError(f"beam.gaussians must be >= 1, got {value}")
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
    Gaussians the burst fit may use (a fringe probe has no l to take it from); petal_radius:
    the envelope's 1/e² radius w0, px, which bounds training orbits as r_p does for an LG beam.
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
            object.__setattr__(self, "gaussians", _check_gaussians(self.gaussians))

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        u = x * math.cos(self.angle) + y * math.sin(self.angle)
        envelope = np.exp(-2.0 * (x * x + y * y) / (self.w0 * self.w0))
        return envelope * np.cos(math.pi * u / self.fringe_spacing) ** 2

    @property
    def petal_radius(self) -> float:
        """r_p, px: the envelope's 1/e² radius w0 — the half-width that bounds training orbits,
        D − r_p − r < R < D + r_p + r, as r_p does for an LG beam (Sec. 2)."""
        return self.w0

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
            object.__setattr__(self, "gaussians", _check_gaussians(self.gaussians))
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


# --- coherent LG superpositions ----------------------------------------------------------------

#: Range limits of a :class:`SuperpositionBeam`: |l| ≤ MAX_MODE_L, p ≤ MAX_MODE_P, at most
#: MAX_MODES modes (the peak search and the log-domain profile are checked up to these).
MAX_MODE_L = 40
MAX_MODE_P = 20
MAX_MODES = 16

#: s = 2ρ²/w0² beyond which an LG profile (p ≤ MAX_MODE_P, |l| ≤ MAX_MODE_L) is taken as exactly
#: 0: there log|u| < −4e5, far below the smallest float64.
_S_ZERO = 1e6


def lg_log_radial_amplitude(s: np.ndarray, l: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """(log |R(s)|, sign R(s)) of the unit-power LG_p^l radial amplitude at s = 2ρ²/w0².

    R(s) = √(2 p!/(π (p+|l|)!)) · s^{|l|/2} · L_p^{|l|}(s) · e^{−s/2}, so that
    LG_p^l(ρ, φ) = R(s)·e^{ilφ}/w0 (SLM facts Sec. 2; :func:`angvel.instrument.optics.fields.lg_mode`).
    l: any integer (l = 0: the axis is bright); p ≥ 0. log |R| is −inf at zeros of the profile
    (the axis for l ≠ 0, radial nodes for p > 0) and for s ≥ 1e6, where R underflows anyway.
    """
    s = np.asarray(s, dtype=np.float64)
    al = abs(int(l))
    log_norm = 0.5 * (math.log(2.0) + special.gammaln(p + 1) - math.log(math.pi) - special.gammaln(p + al + 1))
    small = np.where(s < _S_ZERO, s, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lag = special.eval_genlaguerre(p, al, small)
        out = log_norm + np.log(np.abs(lag)) - 0.5 * small
        if al:
            out = out + 0.5 * al * np.log(small)
    out = np.where((s < _S_ZERO) & ~np.isnan(out), out, -np.inf)
    return out, np.sign(lag)


@dataclass(frozen=True)
class LGMode:
    """One component a·e^{iα}·LG_p^l of a :class:`SuperpositionBeam`.

    l: azimuthal index, any integer with |l| ≤ MAX_MODE_L (l = 0 is allowed: LG_0^0 is the
    Gaussian, LG_p^0 a bright-centred ring system); p: radial index, 0 ≤ p ≤ MAX_MODE_P;
    weight: amplitude a ≥ 0 of the unit-power mode (|a|² is its share of the power, the modes
    being orthonormal); phase: α, rad. Raises ParameterError naming the value.
    """

    l: int
    p: int = 0
    weight: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        _validate_mode(self, "mode")

    def describe(self) -> dict:
        """The mode as the scene file's inline table ``{l, p, weight, phase}``."""
        return {"l": self.l, "p": self.p, "weight": self.weight, "phase": self.phase}


def _validate_mode(mode: LGMode, where: str) -> None:
    l = integer(f"{where}.l", mode.l)
    if abs(l) > MAX_MODE_L:
        raise ParameterError(f"{where}.l must satisfy |l| <= {MAX_MODE_L}, got {l}")
    p = integer(f"{where}.p", mode.p)
    if not 0 <= p <= MAX_MODE_P:
        raise ParameterError(f"{where}.p must be in 0 … {MAX_MODE_P}, got {p}")
    object.__setattr__(mode, "l", l)
    object.__setattr__(mode, "p", p)
    object.__setattr__(mode, "weight", nonnegative_float(f"{where}.weight", mode.weight))
    object.__setattr__(mode, "phase", finite_float(f"{where}.phase", mode.phase))


def _as_mode(entry: object, where: str) -> LGMode:
    """An :class:`LGMode` from an LGMode or a mapping ``{l, p, weight, phase}``."""
    if isinstance(entry, LGMode):
        mode = LGMode(entry.l, entry.p, entry.weight, entry.phase)
    elif isinstance(entry, Mapping):
        unknown = set(entry) - {"l", "p", "weight", "phase"}
        if unknown:
            raise ParameterError(f"{where} has unknown keys {sorted(unknown)}; allowed: l, p, weight, phase")
        if "l" not in entry:
            raise ParameterError(f"{where}.l is required")
        mode = object.__new__(LGMode)
        for key, default in (("l", None), ("p", 0), ("weight", 1.0), ("phase", 0.0)):
            object.__setattr__(mode, key, entry.get(key, default))
    else:
        raise ParameterError(f"{where} must be an LGMode or a table {{l, p, weight, phase}}, got {entry!r}")
    _validate_mode(mode, where)
    return mode


def lg_modes(entries: Sequence[LGMode | Mapping[str, object]]) -> tuple[LGMode, ...]:
    """The modes of a :class:`SuperpositionBeam` from :class:`LGMode` objects or tables
    ``{l, p, weight, phase}`` (l required; p = 0, weight = 1, phase = 0 by default), checked:
    1 … MAX_MODES entries, each (l, p) once. Raises ParameterError naming ``beam.modes[i]``."""
    if isinstance(entries, (str, bytes, Mapping, LGMode)) or not isinstance(entries, Sequence):
        raise ParameterError(f"beam.modes must be a list of modes {{l, p, weight, phase}}, got {entries!r}")
    if not 1 <= len(entries) <= MAX_MODES:
        raise ParameterError(f"beam.modes must hold 1 … {MAX_MODES} modes, got {len(entries)}")
    modes = tuple(_as_mode(m, f"beam.modes[{i}]") for i, m in enumerate(entries))
    seen: dict[tuple[int, int], int] = {}
    for i, m in enumerate(modes):
        j = seen.setdefault((m.l, m.p), i)
        if j != i:
            raise ParameterError(
                f"beam.modes[{i}] repeats mode (l = {m.l}, p = {m.p}) of beam.modes[{j}]: "
                "give each (l, p) once, with its total weight and phase"
            )
    return modes


@dataclass(frozen=True)
class SuperpositionBeam(Beam):
    """Coherent superposition of LG modes of one waist, peak-normalized to 1:

        I(ρ, φ) = |Σ_k a_k e^{iα_k} LG_{p_k}^{l_k}(ρ, φ)|² / max_plane |…|²

    with LG_p^l the unit-power mode of the SLM facts Sec. 2 (:func:`lg_log_radial_amplitude`).
    One mode is a :class:`RingBeam`; LG^l + e^{iα} LG^{−l} with equal weights is the
    :class:`PetalBeam` of phase α. Unequal weights and mixed |l| break the 2|l|-fold symmetry,
    so that a burst can depend on where the orbit centre lies (paper Sec. 5, end; Sec. 7). To
    tell the sense of rotation the pattern must also have no mirror line, and that needs the
    phases: with real coefficients (all α_k ∈ {0, π}) f(ρ, −φ) = f(ρ, φ)* and the pattern is
    symmetric under φ → −φ; it has a mirror line at angle φ0 whenever α_k + l_k·φ0 is the same
    for every k modulo π — always for two modes (φ0 = (α2 − α1)/(l1 − l2)), for
    LG_0^4 + 0.6 LG_0^{−4} + 0.3 e^{iα} LG_0^1 when α is a multiple of π/8. E.g. α = 0.5 rad
    leaves no mirror line.

    w0: common waist, px; modes: :class:`LGMode` objects (tables ``{l, p, weight, phase}`` are
    accepted too, see :func:`lg_modes`; 1 … MAX_MODES of them, distinct (l, p), weights ≥ 0
    and not all zero; a mode of weight 0 is kept in the description but takes no part in the
    pattern); gaussians: how many
    Gaussians the burst fit may use (default 2·max|l| over the weighted modes, at least 1 —
    the 2|l| of a petal or ring beam). Raises ParameterError naming the bad value.

    Peak: the maximum of |Σ|² is found on a polar grid (azimuthal samples by FFT, ≥ 16 per
    period of the pattern's highest azimuthal frequency max l − min l; radial step ≤ 1/16 of the
    finest radial feature w0/√(2(2p+|l|+1))), then refined from the six best grid maxima by
    zooming (11 × 11 samples over ±2 steps about the best point, step ÷ 2.5) down to
    1e-11·w0; the peak is the largest value ever sampled, so the normalized intensity exceeds 1
    only by the curvature over that last step, below 1e-15 (tested on dense grids).
    ``petal_radius``: r_p = max_k w0·√((2p_k + |l_k| + 1)/2), the second-moment radius of the
    widest weighted mode (facts Sec. 4; for p = 0 the paper's r_p = w0·√((|l|+1)/2) of Sec. 2,
    equal to :attr:`PetalBeam.petal_radius`), which bounds the training orbits
    D − r_p − r < R < D + r_p + r. ``extent()``: the radius beyond which the envelope
    (Σ_k a_k |R_k(ρ)|)², an upper bound of the unnormalized intensity, is below DARK_LEVEL of
    the peak (for one mode, the mode's own extent, as :meth:`RingBeam.extent`).
    """

    w0: float
    modes: tuple[LGMode, ...]
    gaussians: int | None = None
    _peak: float = field(init=False, repr=False, compare=False)
    _extent: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "w0", positive_float("beam.w0", self.w0))
        modes = lg_modes(self.modes)
        if not any(m.weight > 0 for m in modes):
            raise ParameterError("beam.modes: at least one weight must be > 0, got all 0")
        object.__setattr__(self, "modes", modes)
        if self.gaussians is None:
            g = max(1, 2 * max(abs(m.l) for m in self._lit_modes))
        else:
            g = _check_gaussians(self.gaussians)
        object.__setattr__(self, "gaussians", g)
        object.__setattr__(self, "_peak", _superposition_peak(self._lit_modes))
        object.__setattr__(self, "_extent", self.w0 * _superposition_extent(self._lit_modes, self._peak))

    @property
    def _lit_modes(self) -> tuple[LGMode, ...]:
        return tuple(m for m in self.modes if m.weight > 0)

    def unnormalized_field(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Σ_k a_k e^{iα_k} R_k(2ρ²/w0²) e^{il_kφ} at beam-frame points (x, y), px (complex,
        = w0·Σ a_k e^{iα_k} LG_{p_k}^{l_k}: dimensionless). |…|²/peak is :meth:`intensity`."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return _superposition_field(self._lit_modes, x / self.w0, y / self.w0)

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        f = self.unnormalized_field(x, y)
        return (f.real * f.real + f.imag * f.imag) / self._peak

    def extent(self) -> float:
        return self._extent

    @property
    def petal_radius(self) -> float:
        """r_p, px: the largest second-moment radius w0·√((2p+|l|+1)/2) of the weighted modes
        (class docstring)."""
        return self.w0 * max(math.sqrt((2 * m.p + abs(m.l) + 1) / 2.0) for m in self._lit_modes)

    def cache_key(self) -> tuple:
        return (
            "superposition",
            self.w0,
            tuple((m.l, m.p, m.weight, m.phase % (2 * math.pi)) for m in self.modes if m.weight > 0),
        )

    def describe(self) -> dict:
        return {
            "kind": "superposition",
            "w0": self.w0,
            "modes": [m.describe() for m in self.modes],
            "gaussians": self.gaussians,
        }


def _superposition_field(modes: tuple[LGMode, ...], u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Σ a_k e^{iα_k} R_k e^{il_kφ} at (u, v) = (x, y)/w0."""
    u, v = np.broadcast_arrays(u, v)
    with np.errstate(over="ignore"):  # ρ beyond ~1e154 w0: s = inf, where the profile is 0
        s = 2.0 * (u * u + v * v)
    phi = np.arctan2(v, u)
    out = np.zeros(u.shape, dtype=np.complex128)
    for m in modes:
        log_r, sign = lg_log_radial_amplitude(s, m.l, m.p)
        out += (m.weight * sign * np.exp(log_r)) * np.exp(1j * (m.l * phi + m.phase))
    return out


def _outer_s(modes: tuple[LGMode, ...]) -> float:
    """An s = 2ρ²/w0² beyond every mode's outermost ring (L_p^{|l|} has its zeros below
    4p + 2|l| + 2; the profile then decays monotonically)."""
    return max(4.0 * m.p + 2.0 * abs(m.l) + 2.0 for m in modes)


def _superposition_peak(modes: tuple[LGMode, ...]) -> float:
    """max over the plane of |Σ a_k e^{iα_k} R_k e^{il_kφ}|² (see SuperpositionBeam)."""
    ls = [m.l for m in modes]
    span = max(ls) - min(ls)
    n_phi = max(64, 16 * (span + 1))
    n_phi = scipy.fft.next_fast_len(n_phi)
    finest = min(1.0 / math.sqrt(2.0 * (2 * m.p + abs(m.l) + 1)) for m in modes)
    s_hi = _outer_s(modes) + 80.0  # e^{-40} below the outermost ring of every mode
    rho_hi = math.sqrt(s_hi / 2.0)
    n_rho = int(math.ceil(rho_hi / (finest / 16.0))) + 1
    rho = np.linspace(0.0, rho_hi, n_rho)
    # g_l(ρ) = Σ_{k: l_k = l} a_k e^{iα_k} R_k(ρ); f(ρ, φ_j) = Σ_l g_l(ρ) e^{ilφ_j} by an FFT over φ
    coeff = np.zeros((n_rho, n_phi), dtype=np.complex128)
    s = 2.0 * rho * rho
    for m in modes:
        log_r, sign = lg_log_radial_amplitude(s, m.l, m.p)
        coeff[:, m.l % n_phi] += m.weight * np.exp(1j * m.phase) * sign * np.exp(log_r)
    grid = np.abs(scipy.fft.ifft(coeff, axis=1, norm="forward")) ** 2  # φ_j = 2πj/n_phi
    best = float(grid.max())
    if best <= 0.0:
        raise ParameterError("beam.modes give a field that is zero everywhere")
    local = (grid == ndimage.maximum_filter(grid, size=3, mode=("nearest", "wrap"))) & (grid > 0.5 * best)
    idx = np.argwhere(local)
    order = np.argsort(grid[local])[::-1][:6]
    phis = 2.0 * math.pi * np.arange(n_phi) / n_phi
    h0 = max(rho[1] - rho[0], rho_hi * 2.0 * math.pi / n_phi)
    offsets = np.arange(-5, 6, dtype=np.float64) / 2.5  # an 11 × 11 stencil over ±2 steps
    for i_rho, i_phi in idx[order]:
        r0, p0 = rho[i_rho], phis[i_phi]
        cx, cy, h = r0 * math.cos(p0), r0 * math.sin(p0), h0
        # zoom: sample ±2h around the best point, move there, shrink the step by 2.5
        while h > 1e-11:
            u = cx + h * offsets[None, :]
            v = cy + h * offsets[:, None]
            f = _superposition_field(modes, u, v)
            vals = f.real * f.real + f.imag * f.imag
            k = int(np.argmax(vals))
            best = max(best, float(vals.flat[k]))
            cy, cx = float(v[k // offsets.size, 0]), float(u[0, k % offsets.size])
            h /= 2.5
    return best


def _superposition_extent(modes: tuple[LGMode, ...], peak: float) -> float:
    """ρ/w0 beyond which (Σ_k a_k |R_k|)² < DARK_LEVEL·peak (the envelope decays monotonically
    beyond every mode's outermost ring)."""
    target = math.log(DARK_LEVEL * peak)

    def log_bound2(s: float) -> float:
        terms = [math.log(m.weight) + float(lg_log_radial_amplitude(np.array([s]), m.l, m.p)[0][0]) for m in modes]
        return 2.0 * float(special.logsumexp(terms))

    s_lo = _outer_s(modes)
    if log_bound2(s_lo) < target:
        return math.sqrt(s_lo / 2.0)  # already dark there: a larger radius is still "dark beyond"
    s_hi = 2.0 * s_lo + 10.0
    while log_bound2(s_hi) >= target:
        s_hi *= 1.5
    s_root = optimize.brentq(lambda v: log_bound2(v) - target, s_lo, s_hi, xtol=1e-12, rtol=1e-14)
    return math.sqrt(s_root / 2.0)


# --- random-phase (speckle) probe ---------------------------------------------------------------

#: Version of the random-phase recipe; it enters the cache key (and so the scene hash), so
#: that a changed recipe can never be mistaken for the pattern an old scene meant.
RANDOM_PHASE_RECIPE = 1
#: Zero padding of the SLM window for the far field: the Fourier-plane samples are
#: 1/(PAD·(2⌈a⌉+1)) cycles/px apart, 4× the intensity's Nyquist rate.
RANDOM_PHASE_PADDING = 8
#: Largest aperture radius, SLM px (bounds the FFT to ≈ 2100² samples).
MAX_APERTURE_PX = 128.0
#: Fraction of the far-field power the lit disc holds: 1 − e^{−2}, as a Gaussian's 1/e² radius.
LIT_FRACTION = 1.0 - math.exp(-2.0)


def _odd_fast_len(n: int) -> int:
    """The smallest odd FFT-friendly length ≥ n (odd: the DC bin is the window's centre)."""
    m = scipy.fft.next_fast_len(n)
    while m % 2 == 0:
        m = scipy.fft.next_fast_len(m + 1)
    return m


def random_phase_screen(seed: int, size: int, correlation_length: float, phase_std: float) -> np.ndarray:
    """A smooth random phase θ = σ_φ·n on a ``size × size`` patch ([row, col], rad).

    n: white noise from ``numpy.random.default_rng(seed).standard_normal`` on the patch plus a
    margin of 4σ_k on every side, filtered by a Gaussian of σ_k = ℓ_c/2 (periodic, truncated
    at 4σ_k, so the margin keeps the wrap-around out of the patch) and divided by the discrete
    kernel's norm √(Σ k²): a zero-mean, unit-variance Gaussian field with autocorrelation
    exp(−Δ²/ℓ_c²) (ℓ_c, SLM px, the 1/e radius). σ_φ (``phase_std``, rad) is the ensemble
    standard deviation. Raises ParameterError for a negative or non-integer seed, size < 1,
    ℓ_c < 1 px or σ_φ ≤ 0.
    """
    seed = integer("seed", seed)
    if seed < 0:
        raise ParameterError(f"seed must be >= 0, got {seed}")
    size = integer("size", size)
    if size < 1:
        raise ParameterError(f"size must be >= 1 px, got {size}")
    lc = positive_float("correlation_length", correlation_length)
    if lc < 1.0:
        raise ParameterError(f"correlation_length must be >= 1 SLM px, got {correlation_length!r}")
    sigma = positive_float("phase_std", phase_std)
    sigma_k = 0.5 * lc
    margin = int(math.ceil(4.0 * sigma_k))
    n = size + 2 * margin
    white = np.random.default_rng(seed).standard_normal((n, n))
    smooth = ndimage.gaussian_filter(white, sigma_k, mode="wrap", truncate=4.0)
    delta = np.zeros((2 * margin + 1, 2 * margin + 1))
    delta[margin, margin] = 1.0
    norm = math.sqrt(float(np.sum(ndimage.gaussian_filter(delta, sigma_k, mode="constant", truncate=4.0) ** 2)))
    return sigma * smooth[margin : margin + size, margin : margin + size] / norm


@dataclass(frozen=True)
class RandomPhaseBeam(Beam):
    """A speckle probe: the far field of a seeded, smooth random phase shown on the SLM (the
    "known but random structure of light" of paper Sec. 7), peak-normalized to 1.

    SLM plane (SLM px, the patch of (2⌈a⌉+1)² pixels centred on the beam axis):

        u(x, y) = E_in(ρ)·circ(ρ ≤ a)·e^{iθ(x, y)},  E_in = exp(−ρ²/w_in²)

    θ = σ_φ·n with n a zero-mean, unit-variance Gaussian random field of autocorrelation
    exp(−Δ²/ℓ_c²) (:func:`random_phase_screen`: seeded white noise filtered by a Gaussian;
    σ_φ is the ensemble standard deviation, not the realization's).
    Probe plane: the Fourier plane of a lens, G(ν) = Σ u e^{−2πi ν·r} on the window
    zero-padded to N ≥ RANDOM_PHASE_PADDING·(2⌈a⌉+1) (odd), I = |G|²/max|G|². The lens'
    focal length is implied by ``radius``: the disc about the axis holding
    LIT_FRACTION = 1 − e^{−2} of the far-field power (as a Gaussian's 1/e² radius) is scaled to
    ``radius`` sim px (:attr:`lit_radius_cycles` is that radius in cycles per SLM px); the
    intensity between the samples is bilinear. A circular field stop of radius
    ``field_stop``·radius in an image of the probe plane cuts the far tails (the aperture's
    diffraction and the speckle halo; :attr:`stopped_fraction` of the power): beyond it I = 0.
    The pattern is a function of (seed, parameters, RANDOM_PHASE_RECIPE) only.

    seed: integer ≥ 0; radius: lit radius r_lit in the probe plane, px (also
    :attr:`petal_radius`, which bounds the training orbits); correlation_length: ℓ_c, SLM px
    (≥ 1); phase_std: σ_φ, rad (> 0; ≳ π for a developed speckle, the unscattered fraction is
    e^{−σ_φ²}); aperture: a, radius of the circular aperture on the SLM, SLM px (4 … 128);
    input_waist: w_in, 1/e² intensity radius of the Gaussian input beam, SLM px; field_stop:
    stop radius / lit radius (≥ 1.5); gaussians: how many Gaussians the burst fit may use
    (default: the number of speckle grains across the lit diameter, 4·a·ν_lit rounded, ≥ 1 —
    the mean grain is 1/(2a) cycles/px wide).
    Raises ParameterError naming the value; also when the speckle is too broad for the SLM's
    pixels (the stop would reach past ±½ cycles/px, i.e. the phase gradient aliases: raise
    ℓ_c or lower σ_φ).
    """

    seed: int
    radius: float = 150.0
    correlation_length: float = 32.0
    phase_std: float = math.pi
    aperture: float = 64.0
    input_waist: float = 64.0
    field_stop: float = 3.0
    gaussians: int | None = None
    _image: ImageBeam = field(init=False, repr=False, compare=False)
    _nu_lit: float = field(init=False, repr=False, compare=False)
    _stopped: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        seed = integer("beam.seed", self.seed)
        if seed < 0:
            raise ParameterError(f"beam.seed must be >= 0, got {seed}")
        object.__setattr__(self, "seed", seed)
        object.__setattr__(self, "radius", positive_float("beam.radius", self.radius))
        lc = positive_float("beam.correlation_length", self.correlation_length)
        if lc < 1.0:
            raise ParameterError(f"beam.correlation_length must be >= 1 SLM px, got {self.correlation_length!r}")
        object.__setattr__(self, "correlation_length", lc)
        object.__setattr__(self, "phase_std", positive_float("beam.phase_std", self.phase_std))
        a = positive_float("beam.aperture", self.aperture)
        if not 4.0 <= a <= MAX_APERTURE_PX:
            raise ParameterError(f"beam.aperture must be in 4 … {MAX_APERTURE_PX:g} SLM px, got {self.aperture!r}")
        object.__setattr__(self, "aperture", a)
        object.__setattr__(self, "input_waist", positive_float("beam.input_waist", self.input_waist))
        stop = positive_float("beam.field_stop", self.field_stop)
        if stop < 1.5:
            raise ParameterError(f"beam.field_stop must be >= 1.5 (× the lit radius), got {self.field_stop!r}")
        object.__setattr__(self, "field_stop", stop)
        if self.gaussians is not None:
            object.__setattr__(self, "gaussians", _check_gaussians(self.gaussians))
        self._build()

    # -- the SLM plane ---------------------------------------------------------------------------
    @property
    def patch_size(self) -> int:
        """Side of the SLM patch, 2⌈a⌉ + 1 SLM px (odd: the axis is its centre pixel)."""
        return 2 * int(math.ceil(self.aperture)) + 1

    @property
    def window_size(self) -> int:
        """N, side of the zero-padded window whose DFT gives the probe plane (odd)."""
        return _odd_fast_len(RANDOM_PHASE_PADDING * self.patch_size)

    def slm_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame (x, y) of the patch's pixel centres, SLM px, as (rows, cols) arrays (y up)."""
        half = (self.patch_size - 1) // 2
        c = np.arange(-half, half + 1, dtype=np.float64)
        return np.meshgrid(c, -c)

    def slm_phase(self) -> np.ndarray:
        """θ on the patch ([row, col], rad, unwrapped; zero-mean ensemble): the SLM pattern,
        :func:`random_phase_screen` of the beam's seed, patch size, ℓ_c and σ_φ."""
        return random_phase_screen(self.seed, self.patch_size, self.correlation_length, self.phase_std)

    def input_amplitude(self) -> np.ndarray:
        """E_in·circ(ρ ≤ a) on the patch ([row, col]): the Gaussian input through the aperture,
        amplitude 1 on the axis."""
        x, y = self.slm_coordinates()
        rho2 = x * x + y * y
        amp = np.exp(-rho2 / (self.input_waist * self.input_waist))
        return np.where(rho2 <= self.aperture * self.aperture, amp, 0.0)

    def slm_field(self, phase: np.ndarray | None = None) -> np.ndarray:
        """u = E_in·circ·e^{iθ} on the patch ([row, col]); ``phase``: θ to use instead of
        :meth:`slm_phase` (e.g. the phase an SLM really shows), rad, patch-shaped.
        Raises ParameterError for a phase of another shape or with non-finite values."""
        theta = self.slm_phase() if phase is None else np.asarray(phase, dtype=np.float64)
        if theta.shape != (self.patch_size, self.patch_size):
            raise ParameterError(f"phase must be {self.patch_size}x{self.patch_size} (the patch), got {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise ParameterError("phase contains non-finite values")
        return self.input_amplitude() * np.exp(1j * theta)

    # -- the probe plane -------------------------------------------------------------------------
    def far_field_power(self, phase: np.ndarray | None = None) -> np.ndarray:
        """|G(ν)|²/N² on the N × N window ([row, col], DC at the centre, row 0 at +ν_y max):
        Σ over the window = Σ|u|² over the patch (Parseval). ``phase`` as :meth:`slm_field`."""
        u = self.slm_field(phase)
        n, p = self.window_size, self.patch_size
        buf = np.zeros((n, n), dtype=np.complex128)
        buf[:p, :p] = u
        g = scipy.fft.fftshift(scipy.fft.fft2(buf))
        return (g.real * g.real + g.imag * g.imag) / float(n * n)

    def lit_power(self, phase: np.ndarray | None = None) -> float:
        """Power in the lit disc (radius :attr:`lit_radius_cycles`) of the far field of
        ``phase`` (default the beam's own), in units of Σ|E_in|² on the patch's pixels
        (E_in = 1 on the axis). For the beam's own phase it is LIT_FRACTION·Σ|u|²."""
        power = self.far_field_power(phase)
        return float(np.sum(power[self._radius_bins() <= self._nu_lit * self.window_size]))

    def _radius_bins(self) -> np.ndarray:
        n = self.window_size
        k = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
        return np.hypot(k[None, :], k[:, None])

    def _build(self) -> None:
        n = self.window_size
        power = self.far_field_power()
        total = float(power.sum())
        rb = self._radius_bins()
        # encircled power on 1/8-bin shells, then the radius holding LIT_FRACTION (linear in-shell)
        shell = np.floor(rb * 8.0).astype(np.intp)
        cum = np.cumsum(np.bincount(shell.ravel(), weights=power.ravel())) / total
        j = int(np.searchsorted(cum, LIT_FRACTION))
        lo = cum[j - 1] if j > 0 else 0.0
        r_lit_bins = (j + (LIT_FRACTION - lo) / (cum[j] - lo)) / 8.0
        stop_bins = self.field_stop * r_lit_bins
        if stop_bins > (n - 1) / 2.0:
            raise ParameterError(
                f"beam: the speckle is too broad for the SLM pixels (lit radius {r_lit_bins / n:.3f} "
                f"cycles/px, field stop at {stop_bins / n:.3f} > 0.5 cycles/px): raise "
                f"correlation_length ({self.correlation_length:g}) or lower phase_std ({self.phase_std:g})"
            )
        c = (n - 1) // 2
        half = int(math.ceil(stop_bins)) + 1
        crop = power[c - half : c + half + 1, c - half : c + half + 1]
        inside = rb[c - half : c + half + 1, c - half : c + half + 1] <= stop_bins
        object.__setattr__(self, "_nu_lit", r_lit_bins / n)
        object.__setattr__(self, "_stopped", 1.0 - float(crop[inside].sum()) / total)
        object.__setattr__(
            self, "_image",
            ImageBeam(np.where(inside, crop, 0.0), scale=self.radius / r_lit_bins, source=f"random_phase(seed={self.seed})"),
        )
        if self.gaussians is None:
            object.__setattr__(self, "gaussians", max(1, round(4.0 * self.aperture * self._nu_lit)))

    @property
    def lit_radius_cycles(self) -> float:
        """ν_lit: radius of the lit disc in SLM spatial frequency, cycles/px."""
        return self._nu_lit

    @property
    def scale(self) -> float:
        """Probe-plane px per far-field sample (1/N cycles/px)."""
        return self._image.scale

    @property
    def stopped_fraction(self) -> float:
        """Fraction of the far-field power outside the field stop (cut from the probe)."""
        return self._stopped

    @property
    def petal_radius(self) -> float:
        """r_p = the lit radius, px (bounds the training orbits, D − r_p − r < R < D + r_p + r)."""
        return self.radius

    @property
    def stop_radius(self) -> float:
        """Radius of the field stop in the probe plane, px."""
        return self.field_stop * self.radius

    def intensity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        inside = np.hypot(x, y) <= self.stop_radius
        return np.where(inside, self._image.intensity(np.where(inside, x, 0.0), np.where(inside, y, 0.0)), 0.0)

    def extent(self) -> float:
        """The field stop's radius, px (the intensity is exactly 0 beyond it)."""
        return self.stop_radius

    def cache_key(self) -> tuple:
        return (
            "random_phase", RANDOM_PHASE_RECIPE, self.seed, self.radius, self.correlation_length,
            self.phase_std, self.aperture, self.input_waist, self.field_stop,
        )

    def describe(self) -> dict:
        return {
            "kind": "random_phase",
            "seed": self.seed,
            "radius": self.radius,
            "correlation_length": self.correlation_length,
            "phase_std": self.phase_std,
            "aperture": self.aperture,
            "input_waist": self.input_waist,
            "field_stop": self.field_stop,
            "gaussians": self.gaussians,
        }
