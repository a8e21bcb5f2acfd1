"""SLM models and their specifications, as data.

Each entry of :data:`SLM_MODELS` gives resolution, pixel pitch, bit depth and phase stroke.
The numbers and their provenance are those of the SLM facts sheet Sec. 3; the paper's device
(Sec. 3.1) is the Cambridge Correlators SDE1024, a reflective TN-LCOS panel with about 0.8π of
phase stroke at the HeNe wavelength. Entries marked "unverified" in :attr:`SLMModel.source`
are from product pages or public code that were not checked against a datasheet.

Look a model up by name with :func:`slm_model` (case, spaces and hyphens are ignored).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Mapping

from angvel.instrument.checks import integer, positive_float
from angvel.instrument.sim.grid import Grid

from angvel.instrument.optics.errors import SlmParameterError, UnknownSlmModelError
from angvel.instrument.optics.lut import PhaseLUT


@dataclass(frozen=True)
class SLMModel:
    """Specification of a phase-only SLM panel (also the constraints of an SLM driver).

    name: model name; vendor: maker; width, height: pixels (columns, rows); pitch_um: pixel
    pitch, µm; bit_depth: bits per gray level; phase_stroke: phase delay Δ between the lowest
    and the highest gray level, rad, at ``stroke_wavelength_um`` (µm); technology: panel type;
    source: provenance of the numbers.
    Raises SlmParameterError for a non-positive size, pitch or stroke, or a bit depth outside
    1 … 16.
    """

    name: str
    vendor: str
    width: int
    height: int
    pitch_um: float
    bit_depth: int
    phase_stroke: float
    stroke_wavelength_um: float
    technology: str
    source: str

    def __post_init__(self) -> None:
        for f in ("width", "height"):
            v = integer(f"slm.{f}", getattr(self, f))
            if v < 2:
                raise SlmParameterError(f"slm.{f} must be >= 2 px, got {v}")
            object.__setattr__(self, f, v)
        b = integer("slm.bit_depth", self.bit_depth)
        if not 1 <= b <= 16:
            raise SlmParameterError(f"slm.bit_depth must be between 1 and 16, got {b}")
        object.__setattr__(self, "bit_depth", b)
        for f in ("pitch_um", "phase_stroke", "stroke_wavelength_um"):
            object.__setattr__(self, f, positive_float(f"slm.{f}", getattr(self, f)))

    @property
    def levels(self) -> int:
        """Number of gray levels, 2^bit_depth."""
        return 2**self.bit_depth

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (height, width) of a frame."""
        return (self.height, self.width)

    @property
    def aperture_mm(self) -> tuple[float, float]:
        """Active area (width, height), mm."""
        return (self.width * self.pitch_um * 1e-3, self.height * self.pitch_um * 1e-3)

    def grid(self) -> Grid:
        """The panel's pixel grid (beam frame centred on the panel, x right, y up, SLM px)."""
        return Grid(self.width, self.height, pixel_pitch_um=self.pitch_um)

    def default_lut(self) -> PhaseLUT:
        """The affine calibration φ(g) = Δ·g/(2^b − 1) implied by the spec (Δ = phase_stroke)."""
        return PhaseLUT.linear(self.phase_stroke, self.bit_depth)

    def cropped(self, width: int, height: int) -> "SLMModel":
        """The same panel restricted to a centred ``width × height`` region of interest (px),
        e.g. for fast simulation. Raises SlmParameterError if larger than the panel."""
        w = integer("width", width)
        h = integer("height", height)
        if w > self.width or h > self.height:
            raise SlmParameterError(
                f"region {w}x{h} px is larger than the {self.name} panel "
                f"({self.width}x{self.height} px)"
            )
        return replace(self, name=f"{self.name}[{w}x{h}]", width=w, height=h)

    def describe(self) -> dict:
        """The specification as a plain dict."""
        return {
            "name": self.name,
            "vendor": self.vendor,
            "width": self.width,
            "height": self.height,
            "pitch_um": self.pitch_um,
            "bit_depth": self.bit_depth,
            "phase_stroke_rad": self.phase_stroke,
            "stroke_wavelength_um": self.stroke_wavelength_um,
            "technology": self.technology,
        }


def _key(name: str) -> str:
    return re.sub(r"[^0-9A-Z]", "", name.upper())


_TABLE = (
    SLMModel(
        name="SDE1024",
        vendor="Cambridge Correlators",
        width=1024,
        height=768,
        pitch_um=9.0,
        bit_depth=8,
        phase_stroke=0.8 * math.pi,
        stroke_wavelength_um=0.6328,
        technology="reflective TN-LCOS (phase-mostly with polariser/analyser set)",
        source="paper Sec. 3.1 (device); XGA 1024x768, 9 um, 8-bit, ~0.8 pi at red reported "
        "(Stony Brook Laser Teaching Center SDE1024 project, facts sheet [SB])",
    ),
    SLMModel(
        name="PLUTO-2",
        vendor="Holoeye",
        width=1920,
        height=1080,
        pitch_um=8.0,
        bit_depth=8,
        phase_stroke=2.0 * math.pi,
        stroke_wavelength_um=0.6328,
        technology="reflective PA-LCOS",
        source="unverified product specs; >= 2 pi with a wavelength LUT (facts sheet Sec. 3)",
    ),
    SLMModel(
        name="MEADOWLARK-1920x1152",
        vendor="Meadowlark Optics",
        width=1920,
        height=1152,
        pitch_um=9.2,
        bit_depth=8,
        phase_stroke=2.0 * math.pi,
        stroke_wavelength_um=0.6328,
        technology="reflective PA-LCOS (8-12 bit; LUT file needed)",
        source="pitch unverified; resolution from product text [MLG] (facts sheet Sec. 3)",
    ),
    SLMModel(
        name="X13138",
        vendor="Hamamatsu",
        width=1272,
        height=1024,
        pitch_um=12.5,
        bit_depth=8,
        phase_stroke=2.0 * math.pi,
        stroke_wavelength_um=0.6328,
        technology="reflective PA-LCOS",
        source="resolution from public code [HM]; pitch unverified (facts sheet Sec. 3)",
    ),
    SLMModel(
        name="EXULUS-HD",
        vendor="Thorlabs",
        width=1920,
        height=1080,
        pitch_um=6.4,
        bit_depth=8,
        phase_stroke=2.0 * math.pi,
        stroke_wavelength_um=0.6328,
        technology="reflective PA-LCOS (2 pi at design wavelength, no user LUT)",
        source="pitch from public Matlab script [EXS] (facts sheet Sec. 3)",
    ),
)

#: The table of known SLM models, keyed by name.
SLM_MODELS: Mapping[str, SLMModel] = MappingProxyType({m.name: m for m in _TABLE})


def slm_model(name: str) -> SLMModel:
    """The :class:`SLMModel` called ``name`` (case, spaces, hyphens and underscores ignored).

    Raises UnknownSlmModelError naming the value and listing the known models.
    """
    if not isinstance(name, str):
        raise UnknownSlmModelError(f"SLM model name must be a string, got {name!r}")
    wanted = _key(name)
    for model in SLM_MODELS.values():
        if _key(model.name) == wanted:
            return model
    known = ", ".join(SLM_MODELS)
    raise UnknownSlmModelError(f"unknown SLM model {name!r}; known models: {known}")
