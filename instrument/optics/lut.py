"""Phase calibration lookup table of an SLM: gray level g ↔ phase delay φ(g).

The map from phase to gray level is fixed by the device calibration and never depends on the
hologram's content (SLM facts sheet Sec. 1.5): a hologram phase θ (rad, measured from the
phase of gray level 0) is shown as the gray level whose calibrated phase is nearest to θ.
Stretching a hologram's own min..max onto 0..255 is *not* done here; it is wrong unless 255
happens to be that span.

Symbols: g gray level (0 … 2^b − 1 for bit depth b); φ(g) phase delay of level g relative to
level 0, rad; g_2π the (possibly fractional) gray level of a 2π delay, g_2π = 2π / (mean step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import finite_float, integer, positive_float

from angvel.instrument.optics.errors import PhaseStrokeError, SlmParameterError

TWO_PI = 2.0 * math.pi

#: A calibrated phase this close to 2π (rad) is taken to be the same level as 0 when wrapping.
_WRAP_TOLERANCE = 1e-9


def _check_bit_depth(bit_depth: object) -> int:
    b = integer("bit_depth", bit_depth)
    if not 1 <= b <= 16:
        raise SlmParameterError(f"bit_depth must be between 1 and 16, got {b}")
    return b


@dataclass(frozen=True, eq=False)
class PhaseLUT:
    """Calibrated phase delay φ(g), rad, of each gray level g = 0 … levels − 1.

    phases: 1-D array of ≥ 2 finite, strictly increasing phases, rad. It is stored relative
    to level 0 (φ(0) = 0); a measured curve with an offset is shifted, since a global phase
    is irrelevant. Raises SlmParameterError for a table that is not strictly increasing,
    not finite or too short.
    """

    phases: np.ndarray

    def __post_init__(self) -> None:
        table = np.array(self.phases, dtype=np.float64, copy=True)
        if table.ndim != 1 or table.size < 2:
            raise SlmParameterError(
                f"phase LUT must be a 1-D table of at least 2 levels, got shape {table.shape}"
            )
        if table.size > 65536:
            raise SlmParameterError(f"phase LUT has {table.size} levels, more than 16 bits")
        if not np.all(np.isfinite(table)):
            raise SlmParameterError("phase LUT contains non-finite phases")
        steps = np.diff(table)
        if np.any(steps <= 0.0):
            bad = int(np.argmax(steps <= 0.0))
            raise SlmParameterError(
                f"phase LUT must increase strictly with gray level; level {bad + 1} has phase "
                f"{table[bad + 1]!r} <= {table[bad]!r} of level {bad}"
            )
        table -= table[0]
        table.setflags(write=False)
        object.__setattr__(self, "phases", table)

    # -- constructors ---------------------------------------------------------------------

    @classmethod
    def linear(cls, stroke: float, bit_depth: int = 8) -> "PhaseLUT":
        """An affine calibration φ(g) = Δ·g/(2^b − 1): stroke Δ (rad) reached at the top level.

        For Δ = 2π the top level is the 2π ≡ 0 level (g_2π = 2^b − 1).
        Raises SlmParameterError for a non-positive stroke or a bit depth outside 1 … 16.
        """
        delta = positive_float("stroke", stroke)
        b = _check_bit_depth(bit_depth)
        n = 2**b
        return cls(delta * np.arange(n, dtype=np.float64) / (n - 1))

    @classmethod
    def from_two_pi_level(cls, two_pi_level: float, bit_depth: int = 8) -> "PhaseLUT":
        """An affine calibration with 2π at gray level g_2π: φ(g) = 2π·g/g_2π, g = 0 … 2^b − 1.

        E.g. g_2π = 82 for a 1920×1080 SLM set up so (facts sheet Sec. 1.5); levels above
        g_2π give more than 2π. Raises SlmParameterError for g_2π ≤ 0.
        """
        g2pi = positive_float("two_pi_level", two_pi_level)
        b = _check_bit_depth(bit_depth)
        return cls(TWO_PI * np.arange(2**b, dtype=np.float64) / g2pi)

    @classmethod
    def power_law(cls, stroke: float, gamma: float, bit_depth: int = 8) -> "PhaseLUT":
        """A non-linear response φ(g) = Δ·(g/(2^b − 1))^γ, rad — a model of an SLM whose real
        response differs from an affine calibration (γ = 1 is :meth:`linear`).

        Raises SlmParameterError for a non-positive stroke or γ.
        """
        delta = positive_float("stroke", stroke)
        gam = positive_float("gamma", gamma)
        b = _check_bit_depth(bit_depth)
        n = 2**b
        return cls(delta * (np.arange(n, dtype=np.float64) / (n - 1)) ** gam)

    def scaled(self, factor: float) -> "PhaseLUT":
        """This response with every phase multiplied by ``factor`` (a calibration-scale error,
        e.g. 1.05 for an SLM that delays 5 % more than calibrated). Raises for factor ≤ 0."""
        return PhaseLUT(self.phases * positive_float("factor", factor))

    # -- properties -----------------------------------------------------------------------

    @property
    def levels(self) -> int:
        """Number of gray levels."""
        return int(self.phases.size)

    @property
    def stroke(self) -> float:
        """Δ = φ(top level) − φ(0), rad: the phase range the table spans."""
        return float(self.phases[-1])

    @property
    def max_step(self) -> float:
        """Largest phase step between neighbouring levels, rad."""
        return float(np.max(np.diff(self.phases)))

    @property
    def two_pi_level(self) -> float:
        """g_2π = 2π / (mean phase step): the (fractional) gray level of a 2π delay."""
        return TWO_PI * (self.levels - 1) / self.stroke

    @property
    def dtype(self) -> np.dtype:
        """uint8 for up to 256 levels, else uint16."""
        return np.dtype(np.uint8) if self.levels <= 256 else np.dtype(np.uint16)

    def covers_full_cycle(self) -> bool:
        """True if the levels reach 2π within one step, so that wrapped phases can be shown."""
        return self.stroke + self.max_step >= TWO_PI - _WRAP_TOLERANCE

    # -- maps -----------------------------------------------------------------------------

    def phase(self, gray: np.ndarray) -> np.ndarray:
        """φ(g), rad, of integer gray levels ``gray``. Raises for levels outside the table."""
        g = np.asarray(gray)
        if not np.issubdtype(g.dtype, np.integer):
            raise SlmParameterError(f"gray levels must be integers, got dtype {g.dtype}")
        if g.size and (g.min() < 0 or g.max() >= self.levels):
            raise SlmParameterError(
                f"gray levels must be in 0 … {self.levels - 1}, got {g.min()} … {g.max()}"
            )
        return self.phases[g]

    def gray(self, theta: np.ndarray, wrap: bool = False) -> np.ndarray:
        """Nearest gray level to each hologram phase θ (rad, relative to level 0).

        wrap=False: θ is taken as is and should lie in [0, stroke]; values outside map to the
        end levels. wrap=True: θ is reduced modulo 2π and the circular distance is used, so
        that 0 and 2π give the same level (levels calibrated at ≥ 2π are not used).
        Round-trip error |φ(gray(θ)) − θ| ≤ max_step/2 (= π/g_2π for an affine table).
        Raises PhaseStrokeError for wrap=True if the table does not reach 2π.
        """
        t = np.asarray(theta, dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise SlmParameterError("hologram phase contains non-finite values")
        if wrap:
            if not self.covers_full_cycle():
                raise PhaseStrokeError(
                    f"a wrapped (2π) phase cannot be shown: the LUT spans only "
                    f"{self.stroke:.4f} rad ({self.stroke / math.pi:.3f}π)"
                )
            n_use = int(np.searchsorted(self.phases, TWO_PI - _WRAP_TOLERANCE, side="left"))
            table = np.append(self.phases[:n_use], TWO_PI)  # index n_use ≡ level 0 at 2π
            t = np.mod(t, TWO_PI)
        else:
            n_use = self.levels
            table = self.phases
        hi = np.clip(np.searchsorted(table, t, side="left"), 0, table.size - 1)
        lo = np.clip(hi - 1, 0, table.size - 1)
        nearest = np.where(np.abs(table[hi] - t) < np.abs(t - table[lo]), hi, lo)
        if wrap:
            nearest = np.where(nearest == n_use, 0, nearest)
        return nearest.astype(self.dtype)

    def describe(self) -> dict:
        """Levels, stroke (rad) and g_2π as a plain dict (for metadata)."""
        return {
            "levels": self.levels,
            "stroke_rad": self.stroke,
            "two_pi_level": self.two_pi_level,
        }


def check_lut_stroke(lut: PhaseLUT, span: float, wraps: bool, name: str) -> None:
    """Raise PhaseStrokeError unless ``lut`` can show an encoding of phase span ``span`` (rad).

    A wrapping encoding needs a table reaching 2π; a non-wrapping one needs span ≤ stroke.
    ``name`` names the encoding in the message.
    """
    span = finite_float("span", span)
    if wraps:
        if not lut.covers_full_cycle():
            raise PhaseStrokeError(
                f"encoding {name!r} needs a full 2π of phase, but the LUT spans only "
                f"{lut.stroke:.4f} rad ({lut.stroke / math.pi:.3f}π)"
            )
    elif span > lut.stroke * (1.0 + 1e-12):
        raise PhaseStrokeError(
            f"encoding {name!r} needs a phase span of {span:.4f} rad ({span / math.pi:.3f}π), "
            f"but the LUT spans only {lut.stroke:.4f} rad ({lut.stroke / math.pi:.3f}π)"
        )
