"""Amplitude encoding of a complex field in a phase-only hologram (Arrizón et al. 2007, paper
ref. [26]; SLM facts sheet Sec. 1).

Relative target s = a·e^{iφ}, 0 ≤ a ≤ 1; carrier phase φ_c = φ + 2π(x/Λx + y/Λy) (rad).
The hologram h = exp(iψ(a, φ_c)) expands as h = Σ_q c_q(a) e^{iqφ_c}; the term q sits at q×carrier
in the Fourier plane. The encoding condition c_1(a) = A·a (A constant) makes the +1 order
exactly A·s; the spatial filter removes every other order.

Encodings are named by formula (numbering differs between authors, facts Sec. 1.2):

==================  ===========================  =================  =========  =============
class               ψ(a, φ_c)                    c_1(a)             A          phase span
==================  ===========================  =================  =========  =============
BesselJ1Encoding    f(a)·sin φ_c                 J1(f)              J1(f_max)  2 f_max
SincEncoding        f(a)·W(φ_c)                  sinc(1 − f)        sinc(1−f_max) 2π f_max
BesselJ0Encoding    φ_c + f(a)·sin φ_c           J0(f)              1          2π (wrapped)
SimpleEncoding      a·W(φ_c)  (control)          sinc(1 − a) ≠ A·a  –          2π
PhaseOnlyEncoding   W(φ_c)    (control)          1 (no amplitude)   –          2π
==================  ===========================  =================  =========  =============

W(φ) wraps φ to [−π, π); sinc(x) = sin(πx)/(πx). BesselJ1Encoding is Arrizón's "type 3"
(Clark et al. 2016 method F): a smooth phase without 2π wraps, exact for a limited phase
stroke Δ with f_max = min(1.8412, Δ/2) (facts Sec. 1.3). SincEncoding ("type 1") stays exact
with f_max = min(1, Δ/2π). f(a) is the inverse of c_1 (tabulated with scipy.special and inverted
by linear interpolation; error in c_1 below 1e-8).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Callable, ClassVar

import numpy as np
from scipy import special

from angvel.instrument.checks import finite_float

from angvel.instrument.optics.errors import SlmParameterError

#: Argument of the maximum of J1 (first zero of J1'), 1.8412; J1 there = 0.5819.
J1_MAX_ARGUMENT = float(special.jnp_zeros(1, 1)[0])
#: First zero of J0, 2.4048.
J0_FIRST_ZERO = float(special.jn_zeros(0, 1)[0])

#: Nodes of the tabulated inverse maps f(a).
_TABLE_SIZE = 16385


def wrap_phase(phi: np.ndarray) -> np.ndarray:
    """W(φ): φ wrapped to [−π, π), rad."""
    return np.mod(np.asarray(phi, dtype=np.float64) + math.pi, 2.0 * math.pi) - math.pi


def _check_amplitude(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise SlmParameterError("relative amplitude a contains non-finite values")
    if a.size and (a.min() < 0.0 or a.max() > 1.0 + 1e-12):
        raise SlmParameterError(
            f"relative amplitude a must lie in [0, 1], got {a.min()!r} … {a.max()!r}"
        )
    return np.clip(a, 0.0, 1.0)


class AmplitudeEncoding(abc.ABC):
    """A phase-only encoding ψ(a, φ_c) of a relative complex field a·e^{iφ} (module docstring).

    Subclasses give the first-order coefficient c_1(a), the amplitude factor A, the phase span
    the hologram needs and whether the phase is shown modulo 2π.
    """

    #: Name used by :func:`encoding_for_stroke` and in metadata.
    name: ClassVar[str] = ""

    @property
    @abc.abstractmethod
    def amplitude_factor(self) -> float:
        """A in c_1(a) = A·a (for the controls: c_1(1))."""

    @property
    @abc.abstractmethod
    def phase_span(self) -> float:
        """max ψ − min ψ over all a, φ_c, rad (2π for wrapped encodings)."""

    @property
    @abc.abstractmethod
    def phase_minimum(self) -> float:
        """min ψ over all a, φ_c, rad; the hologram shows θ = ψ − phase_minimum."""

    @property
    @abc.abstractmethod
    def wraps(self) -> bool:
        """True if θ is shown modulo 2π (the encoding contains 2π phase wraps)."""

    @abc.abstractmethod
    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ(a, φ_c), rad, for relative amplitude a ∈ [0, 1] and carrier phase φ_c (rad)."""

    @abc.abstractmethod
    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1(a): the continuous-limit +1-order coefficient, real."""

    def display_phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """θ = ψ − min ψ (mod 2π if :attr:`wraps`), rad: the phase to show, relative to gray 0.

        The offset is a constant, so the map is content-independent (facts Sec. 1.5).
        Raises SlmParameterError for a outside [0, 1] or non-finite input.
        """
        a = _check_amplitude(a)
        phi_c = np.asarray(carrier_phase, dtype=np.float64)
        if not np.all(np.isfinite(phi_c)):
            raise SlmParameterError("carrier phase contains non-finite values")
        theta = self.phase(a, phi_c) - self.phase_minimum
        if self.wraps:
            theta = np.mod(theta, 2.0 * math.pi)
        return theta

    def describe(self) -> dict:
        """Name, A, span (rad) and wrapping as a plain dict."""
        return {
            "encoding": self.name,
            "amplitude_factor": self.amplitude_factor,
            "phase_span_rad": self.phase_span,
            "wraps": self.wraps,
        }


def _tabulated_inverse(
    func: Callable[[np.ndarray], np.ndarray], f_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """(c, f) nodes of a strictly increasing c = func(f) on [0, f_max], for np.interp(c, ...)."""
    f = np.linspace(0.0, f_max, _TABLE_SIZE)
    c = func(f)
    if np.any(np.diff(c) <= 0.0):
        raise SlmParameterError(f"modulation depth range [0, {f_max!r}] is not monotone")
    return c, f


@dataclass(frozen=True, eq=False)
class BesselJ1Encoding(AmplitudeEncoding):
    """ψ = f(a)·sin φ_c with J1(f(a)) = A·a, A = J1(f_max) (Arrizón type 3; facts Sec. 1.2).

    max_depth f_max: largest modulation depth, rad, 0 < f_max ≤ 1.8412 (the argument of the
    maximum of J1). Phase span 2 f_max, no wrap. Use :meth:`for_stroke` for an SLM with a
    limited stroke Δ. Raises SlmParameterError for f_max out of range.
    """

    max_depth: float = J1_MAX_ARGUMENT
    name: ClassVar[str] = "bessel-j1"
    _table: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        fm = finite_float("max_depth", self.max_depth)
        if not 0.0 < fm <= J1_MAX_ARGUMENT:
            raise SlmParameterError(
                f"max_depth must be in (0, {J1_MAX_ARGUMENT:.6f}] rad, got {self.max_depth!r}"
            )
        object.__setattr__(self, "max_depth", fm)
        object.__setattr__(self, "_table", _tabulated_inverse(special.j1, fm))

    @classmethod
    def for_stroke(cls, stroke: float) -> "BesselJ1Encoding":
        """The exact J1 encoding for phase stroke Δ (rad): f_max = min(1.8412, Δ/2)."""
        delta = finite_float("stroke", stroke)
        if delta <= 0.0:
            raise SlmParameterError(f"stroke must be > 0, got {stroke!r}")
        return cls(min(J1_MAX_ARGUMENT, 0.5 * delta))

    @property
    def amplitude_factor(self) -> float:
        """A = J1(f_max) (0.5819 at full stroke, 0.5122 for Δ = 0.8π)."""
        return float(special.j1(self.max_depth))

    @property
    def phase_span(self) -> float:
        """2 f_max, rad."""
        return 2.0 * self.max_depth

    @property
    def phase_minimum(self) -> float:
        """−f_max, rad."""
        return -self.max_depth

    @property
    def wraps(self) -> bool:
        """False: a smooth phase without 2π wraps."""
        return False

    def depth(self, a: np.ndarray) -> np.ndarray:
        """f(a), rad: the inverse of J1(f) = A·a on [0, f_max]."""
        c, f = self._table
        return np.interp(self.amplitude_factor * _check_amplitude(a), c, f)

    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ = f(a)·sin φ_c, rad."""
        return self.depth(a) * np.sin(carrier_phase)

    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1 = J1(f(a)) = A·a."""
        return special.j1(self.depth(a))


@dataclass(frozen=True, eq=False)
class SincEncoding(AmplitudeEncoding):
    """ψ = f(a)·W(φ_c) with sinc(1 − f(a)) = A·a, A = sinc(1 − f_max) (Arrizón type 1).

    max_depth f_max: 0 < f_max ≤ 1 (dimensionless); span 2π f_max. For f_max = 1 the phase is a
    full blazed 2π sawtooth where a = 1, shown modulo 2π. The sawtooth is on [−π, π): on
    [0, 2π) the first order would carry an amplitude-dependent phase π(f − 1) (facts Sec. 1.2).
    Raises SlmParameterError for f_max out of range.
    """

    max_depth: float = 1.0
    name: ClassVar[str] = "sinc"
    _table: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        fm = finite_float("max_depth", self.max_depth)
        if not 0.0 < fm <= 1.0:
            raise SlmParameterError(f"max_depth must be in (0, 1], got {self.max_depth!r}")
        object.__setattr__(self, "max_depth", fm)
        object.__setattr__(self, "_table", _tabulated_inverse(lambda f: np.sinc(1.0 - f), fm))

    @classmethod
    def for_stroke(cls, stroke: float) -> "SincEncoding":
        """The exact sinc encoding for phase stroke Δ (rad): f_max = min(1, Δ/2π)."""
        delta = finite_float("stroke", stroke)
        if delta <= 0.0:
            raise SlmParameterError(f"stroke must be > 0, got {stroke!r}")
        return cls(min(1.0, delta / (2.0 * math.pi)))

    @property
    def amplitude_factor(self) -> float:
        """A = sinc(1 − f_max) (1 at full 2π stroke)."""
        return float(np.sinc(1.0 - self.max_depth))

    @property
    def phase_span(self) -> float:
        """2π f_max, rad."""
        return 2.0 * math.pi * self.max_depth

    @property
    def phase_minimum(self) -> float:
        """−π f_max, rad."""
        return -math.pi * self.max_depth

    @property
    def wraps(self) -> bool:
        """True for f_max = 1 (full blazed 2π sawtooth), else False."""
        return self.max_depth == 1.0

    def depth(self, a: np.ndarray) -> np.ndarray:
        """f(a): the inverse of sinc(1 − f) = A·a on [0, f_max]."""
        c, f = self._table
        return np.interp(self.amplitude_factor * _check_amplitude(a), c, f)

    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ = f(a)·W(φ_c), rad."""
        return self.depth(a) * wrap_phase(carrier_phase)

    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1 = sinc(1 − f(a)) = A·a."""
        return np.sinc(1.0 - self.depth(a))


@dataclass(frozen=True, eq=False)
class BesselJ0Encoding(AmplitudeEncoding):
    """ψ = φ_c + f(a)·sin φ_c with J0(f(a)) = a, f ∈ [0, 2.4048] (A = 1; Arrizón type 2).

    Contains a full 2π ramp (shown modulo 2π), so it needs an SLM with ≥ 2π of stroke; at
    small a it needs f → 2.4 and puts much power into higher orders (facts Sec. 1.3).
    """

    name: ClassVar[str] = "bessel-j0"
    _table: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # J0 decreases on [0, 2.4048]: tabulate c = −J0(f) (increasing) and invert −a.
        object.__setattr__(
            self, "_table", _tabulated_inverse(lambda f: -special.j0(f), J0_FIRST_ZERO)
        )

    @property
    def amplitude_factor(self) -> float:
        """A = 1."""
        return 1.0

    @property
    def phase_span(self) -> float:
        """2π, rad (shown modulo 2π)."""
        return 2.0 * math.pi

    @property
    def phase_minimum(self) -> float:
        """0 (the phase is wrapped anyway)."""
        return 0.0

    @property
    def wraps(self) -> bool:
        """True: contains a full 2π ramp."""
        return True

    def depth(self, a: np.ndarray) -> np.ndarray:
        """f(a), rad: the inverse of J0(f) = a on [0, 2.4048]."""
        c, f = self._table
        return np.interp(-_check_amplitude(a), c, f)

    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ = φ_c + f(a)·sin φ_c, rad."""
        return carrier_phase + self.depth(a) * np.sin(carrier_phase)

    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1 = J0(f(a)) = a."""
        return special.j0(self.depth(a))


@dataclass(frozen=True, eq=False)
class SimpleEncoding(AmplitudeEncoding):
    """Control, not an exact encoding: ψ = a·W(φ_c) (Clark et al. 2016 method A).

    c_1 = sinc(1 − a) is not proportional to a (a = 0.5 gives 0.637): a biased amplitude.
    """

    name: ClassVar[str] = "simple"

    @property
    def amplitude_factor(self) -> float:
        """1 (c_1 at a = 1; not an exact encoding)."""
        return 1.0

    @property
    def phase_span(self) -> float:
        """2π, rad."""
        return 2.0 * math.pi

    @property
    def phase_minimum(self) -> float:
        """−π, rad."""
        return -math.pi

    @property
    def wraps(self) -> bool:
        """True."""
        return True

    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ = a·W(φ_c), rad."""
        return a * wrap_phase(carrier_phase)

    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1 = sinc(1 − a), not ∝ a."""
        return np.sinc(1.0 - _check_amplitude(a))


@dataclass(frozen=True, eq=False)
class PhaseOnlyEncoding(AmplitudeEncoding):
    """Control: ψ = W(φ_c), the target's phase on a blazed grating with no amplitude mask.

    The +1 order is E_in·e^{iφ} whatever a is (c_1 = 1).
    """

    name: ClassVar[str] = "phase-only"

    @property
    def amplitude_factor(self) -> float:
        """1 (c_1 for every a)."""
        return 1.0

    @property
    def phase_span(self) -> float:
        """2π, rad."""
        return 2.0 * math.pi

    @property
    def phase_minimum(self) -> float:
        """−π, rad."""
        return -math.pi

    @property
    def wraps(self) -> bool:
        """True."""
        return True

    def phase(self, a: np.ndarray, carrier_phase: np.ndarray) -> np.ndarray:
        """ψ = W(φ_c), rad (a is ignored)."""
        return wrap_phase(carrier_phase) + 0.0 * a

    def first_order(self, a: np.ndarray) -> np.ndarray:
        """c_1 = 1: no amplitude modulation."""
        return np.ones_like(_check_amplitude(a))


#: Encoding names accepted by :func:`encoding_for_stroke`.
ENCODING_NAMES = ("bessel-j1", "sinc", "bessel-j0", "simple", "phase-only")


def encoding_for_stroke(name: str, stroke: float) -> AmplitudeEncoding:
    """The encoding called ``name`` (see :data:`ENCODING_NAMES`), sized for phase stroke Δ (rad).

    "bessel-j1" and "sinc" are made exact for Δ (f_max = min(1.8412, Δ/2), resp. min(1, Δ/2π));
    the others need Δ ≥ 2π, which is checked against the LUT when the hologram is made.
    Raises SlmParameterError for an unknown name or Δ ≤ 0.
    """
    key = str(name).strip().lower().replace("_", "-")
    if key == "bessel-j1":
        return BesselJ1Encoding.for_stroke(stroke)
    if key == "sinc":
        return SincEncoding.for_stroke(stroke)
    if key == "bessel-j0":
        return BesselJ0Encoding()
    if key == "simple":
        return SimpleEncoding()
    if key == "phase-only":
        return PhaseOnlyEncoding()
    raise SlmParameterError(f"unknown encoding {name!r}; known encodings: {', '.join(ENCODING_NAMES)}")
