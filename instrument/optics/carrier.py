"""The blazed carrier grating that separates the +1 diffraction order (SLM facts Sec. 1.4).

Carrier phase, beam frame of the SLM (x right, y up, SLM px, origin at the panel centre):

    φ_grating(x, y) = 2π (x cos ϑ + y sin ϑ)/Λ + φ0

Λ: period along the grating vector, SLM px; ϑ: direction of the grating vector from +x, rad
(counter-clockwise); φ0: phase offset, rad. Spatial frequency of the +1 order:
ν = (cos ϑ, sin ϑ)/Λ cycles/px; in the focal plane of a lens of focal length f1 the +1 order
sits at ξ = λ f1 ν / pitch. A period of N px puts order q onto the +1 order when q = 1 + kN
(pixel aliasing): periods ≥ 8 px keep c_1 within 2e-4 of J1 (facts Sec. 1.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import finite_float

from angvel.instrument.optics.errors import CarrierError

#: Smallest carrier period, SLM px (two pixels per period is the Nyquist limit).
MIN_PERIOD_PX = 2.0


@dataclass(frozen=True)
class BlazedCarrier:
    """Linear carrier grating: period Λ (``period_px``, SLM px, ≥ 2), direction ϑ (``angle``,
    rad, of the grating vector from +x) and phase offset φ0 (``phase_offset``, rad).

    Raises CarrierError for a period below 2 px or non-finite values.
    """

    period_px: float = 8.0
    angle: float = 0.0
    phase_offset: float = 0.0

    def __post_init__(self) -> None:
        try:
            period = finite_float("carrier.period_px", self.period_px)
            angle = finite_float("carrier.angle", self.angle)
            offset = finite_float("carrier.phase_offset", self.phase_offset)
        except ValueError as exc:
            raise CarrierError(str(exc)) from None
        if period < MIN_PERIOD_PX:
            raise CarrierError(
                f"carrier.period_px must be >= {MIN_PERIOD_PX:g} SLM pixels, got {self.period_px!r}"
            )
        object.__setattr__(self, "period_px", period)
        object.__setattr__(self, "angle", angle)
        object.__setattr__(self, "phase_offset", offset)

    @property
    def frequency(self) -> tuple[float, float]:
        """(νx, νy) of the +1 order, cycles per SLM px, beam frame."""
        return (math.cos(self.angle) / self.period_px, math.sin(self.angle) / self.period_px)

    def phase(self, x_px: np.ndarray, y_px: np.ndarray) -> np.ndarray:
        """φ_grating at beam-frame points (SLM px), rad (not wrapped)."""
        nx, ny = self.frequency
        return 2.0 * math.pi * (nx * np.asarray(x_px, np.float64) + ny * np.asarray(y_px, np.float64)) + self.phase_offset

    def describe(self) -> dict:
        """Parameters as a plain dict."""
        return {"period_px": self.period_px, "angle_rad": self.angle, "phase_offset_rad": self.phase_offset}
