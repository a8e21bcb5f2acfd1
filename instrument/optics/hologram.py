"""Hologram generation: target field → Arrizón phase hologram on a blazed carrier → gray levels.

Steps (SLM facts Sec. 1 and 2; paper Sec. 3.1):

1. Relative target s = U / E_in on the panel's pixel centres, E_in the assumed input beam;
   a = |s| / M with M = max |s| over the panel, φ = arg s (facts Sec. 2).
2. Carrier phase φ_c = φ + φ_grating (:class:`~angvel.instrument.optics.carrier.BlazedCarrier`).
3. Phase ψ(a, φ_c) of the chosen encoding (:mod:`angvel.instrument.optics.encoding`); shown as
   θ = ψ − min ψ (mod 2π for wrapping encodings), a content-independent offset.
4. Gray level g = nearest level of the calibration LUT (:class:`~angvel.instrument.optics.lut.PhaseLUT`).

The ideal +1 order is then A·U/M (continuous limit), a fraction
η = A²·Σ|U|² / (M²·Σ|E_in|²) of the incident power (facts Sec. 5.4).

Checks before anything is computed: l a non-zero integer, positive waists, a carrier period
≥ 2 px, and order separation — an iris of radius ½|ν_c| about the +1 order must pass
≥ 99 % of the target's spectral power and stay inside the Nyquist band |νx|, |νy| ≤ ½
(facts Sec. 1.4); otherwise :class:`~angvel.drivers.slm.errors.CarrierError` names the period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from angvel.instrument.checks import finite_float, positive_float

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.encoding import AmplitudeEncoding, BesselJ1Encoding
from angvel.instrument.optics.errors import CarrierError, HologramFormatError, SlmParameterError
from angvel.instrument.optics.fields import InputBeam, check_l, lg_mode, petal_field
from angvel.instrument.optics.lut import PhaseLUT, check_lut_stroke
from angvel.instrument.optics.slm_models import SLMModel
from angvel.instrument.optics.relay import fourier_plane

#: Fraction of the target's spectral power the iris must pass (facts Sec. 1.4).
MIN_PASSED_FRACTION = 0.99
#: Iris radius as a fraction of the carrier frequency |ν_c| (facts Sec. 1.4).
IRIS_RADIUS_FRACTION = 0.5
#: Fraction of the target's power that must fall on the panel.
MIN_POWER_ON_PANEL = 0.99
#: Input amplitude below this fraction of its maximum counts as dark.
_DARK_INPUT = 1e-12


@dataclass(frozen=True, eq=False)
class Hologram:
    """A hologram ready to show: gray levels plus what made them.

    gray: (rows, cols) = (height, width) gray levels (uint8 for 8-bit panels), read-only;
    theta: the unquantised phase θ, rad, relative to gray level 0; model: the panel;
    lut: the calibration used; encoding; carrier; normalization: M = max|U/E_in| (units of
    U/E_in); predicted_efficiency: η = A²Σ|U|²/(M²Σ|E_in|²) of the ideal first order;
    metadata: str → str description (l, w0, …) for the PNG text chunks.
    """

    gray: np.ndarray
    theta: np.ndarray
    model: SLMModel
    lut: PhaseLUT
    encoding: AmplitudeEncoding
    carrier: BlazedCarrier
    normalization: float
    predicted_efficiency: float
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the frame."""
        return self.gray.shape

    def describe(self) -> dict:
        """Model, encoding, carrier, LUT and the efficiency estimate as a plain dict."""
        return {
            "slm": self.model.name,
            **self.encoding.describe(),
            **{f"carrier_{k}": v for k, v in self.carrier.describe().items()},
            **{f"lut_{k}": v for k, v in self.lut.describe().items()},
            "predicted_efficiency": self.predicted_efficiency,
            "gray_min": int(self.gray.min()),
            "gray_max": int(self.gray.max()),
            **self.metadata,
        }


def slm_coordinates(model: SLMModel) -> tuple[np.ndarray, np.ndarray]:
    """Beam-frame coordinates of the panel's pixel centres as (rows, cols) arrays, SLM px
    (x right, y up, origin at the panel centre; row 0 at the top)."""
    x, y = model.grid().pixel_centres()
    return np.meshgrid(x, y)


def display_phase(
    a: np.ndarray,
    phi: np.ndarray,
    model: SLMModel,
    carrier: BlazedCarrier,
    encoding: AmplitudeEncoding,
) -> np.ndarray:
    """θ(a, φ + φ_grating), rad, of relative amplitude a ∈ [0, 1] and phase φ (rad) given on
    the panel's pixels ([row, col]); a is used as given (no renormalisation).

    Raises HologramFormatError for arrays not of the panel's shape.
    """
    a = np.asarray(a, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    for name, arr in (("amplitude", a), ("phase", phi)):
        if arr.shape != model.shape:
            raise HologramFormatError(f"{name} shape {arr.shape} does not match {model.name} {model.shape}")
    xx, yy = slm_coordinates(model)
    return encoding.display_phase(a, phi + carrier.phase(xx, yy))


def passed_fraction(target: np.ndarray, model: SLMModel, radius: float, padding: float = 1.0) -> float:
    """Fraction of the target's power within spatial frequency |ν| ≤ radius (cycles/px) of its
    own centre — the power an iris of that radius passes around the +1 order (a power
    measure, so no zero padding is needed)."""
    fp = fourier_plane(target, model.grid(), padding)
    return fp.passed_power((0.0, 0.0), radius) / fp.power


def check_order_separation(
    target: np.ndarray,
    model: SLMModel,
    carrier: BlazedCarrier,
    radius_fraction: float = IRIS_RADIUS_FRACTION,
    min_fraction: float = MIN_PASSED_FRACTION,
) -> float:
    """Check that ``carrier`` separates the +1 order for this target; return the fraction of
    the target's spectral power an iris of radius ``radius_fraction``·|ν_c| passes.

    Raises CarrierError if the iris crosses the Nyquist band (|ν_c,x| + R > ½ or
    |ν_c,y| + R > ½, cycles/px) or passes less than ``min_fraction`` of the power.
    """
    nx, ny = carrier.frequency
    nu = math.hypot(nx, ny)
    radius = radius_fraction * nu
    if abs(nx) + radius > 0.5 or abs(ny) + radius > 0.5:
        raise CarrierError(
            f"carrier.period_px = {carrier.period_px:g} at angle {carrier.angle:g} rad is too short: "
            f"the +1 order at ({nx:.4f}, {ny:.4f}) cycles/px with an iris of radius {radius:.4f} "
            "crosses the Nyquist limit 0.5 cycles/px"
        )
    fraction = passed_fraction(target, model, radius)
    if fraction < min_fraction:
        # the period at which the iris would pass min_fraction, found on the target spectrum
        fp = fourier_plane(target, model.grid(), padding=1.0)
        nu2 = fp.nu_y[:, None] ** 2 + fp.nu_x[None, :] ** 2
        order = np.argsort(nu2, axis=None)
        cum = np.cumsum((np.abs(fp.dft) ** 2).ravel()[order]) / (fp.power * fp.dft.size)
        nu_needed = math.sqrt(float(nu2.ravel()[order][np.searchsorted(cum, min_fraction)]))
        longest = radius_fraction / nu_needed if nu_needed > 0 else math.inf
        raise CarrierError(
            f"carrier.period_px = {carrier.period_px:g} does not separate the orders for this "
            f"target: an iris of radius {radius:.4f} cycles/px (= {radius_fraction:g}/period) passes "
            f"only {100 * fraction:.2f} % of the target spectrum (need {100 * min_fraction:g} %); "
            f"use a period <= {longest:.2f} px or a larger target waist"
        )
    return fraction


def design_hologram(
    target: np.ndarray,
    model: SLMModel,
    input_beam: InputBeam,
    carrier: BlazedCarrier,
    encoding: AmplitudeEncoding | None = None,
    lut: PhaseLUT | None = None,
    metadata: dict[str, str] | None = None,
) -> Hologram:
    """The hologram whose +1 order is ∝ ``target`` (any complex field).

    target: complex U at the panel's pixel centres, (rows, cols) = model.shape (see
    :func:`slm_coordinates`); input_beam: the assumed E_in; carrier: the blazed grating;
    encoding: default :class:`BesselJ1Encoding` sized for the LUT's stroke; lut: default
    ``model.default_lut()``.
    Raises HologramFormatError (shape), SlmParameterError (non-finite or zero target, target
    where the input beam is dark, gray levels not matching the panel), PhaseStrokeError (the
    LUT cannot show the encoding) and CarrierError (orders not separated).
    """
    u = np.asarray(target, dtype=np.complex128)
    if u.shape != model.shape:
        raise HologramFormatError(f"target shape {u.shape} does not match {model.name} {model.shape}")
    if not np.all(np.isfinite(u)):
        raise SlmParameterError("target field contains non-finite values")
    if not np.any(u != 0):
        raise SlmParameterError("target field is zero everywhere")
    lut = model.default_lut() if lut is None else lut
    if lut.levels != model.levels:
        raise SlmParameterError(
            f"LUT has {lut.levels} levels but {model.name} has {model.levels} ({model.bit_depth}-bit)"
        )
    encoding = BesselJ1Encoding.for_stroke(lut.stroke) if encoding is None else encoding
    check_lut_stroke(lut, encoding.phase_span, encoding.wraps, encoding.name)
    check_order_separation(u, model, carrier)

    grid = model.grid()
    xx, yy = slm_coordinates(model)
    e_in = input_beam.amplitude(xx * grid.pixel_pitch_um, yy * grid.pixel_pitch_um)
    lit = e_in > _DARK_INPUT * e_in.max()
    umag = np.abs(u)
    if np.any(~lit & (umag > 1e-6 * umag.max())):
        raise SlmParameterError(
            f"the target extends where the input beam (w_in = {input_beam.waist_um:g} um) is dark; "
            "use a wider input beam or a smaller target"
        )
    s = np.zeros_like(u)
    np.divide(u, e_in, out=s, where=lit)
    m = float(np.abs(s).max())
    a = np.abs(s) / m
    theta = display_phase(a, np.angle(s), model, carrier, encoding)
    gray = lut.gray(theta, wrap=encoding.wraps)
    gray.setflags(write=False)
    theta.setflags(write=False)
    eta = encoding.amplitude_factor**2 * float(np.sum(umag**2)) / (m * m * float(np.sum(e_in**2)))
    return Hologram(
        gray=gray,
        theta=theta,
        model=model,
        lut=lut,
        encoding=encoding,
        carrier=carrier,
        normalization=m,
        predicted_efficiency=eta,
        metadata=dict(metadata or {}),
    )


def _target_on_panel(field: np.ndarray, model: SLMModel, what: str) -> None:
    """Raise SlmParameterError if less than MIN_POWER_ON_PANEL of a unit-power target
    (sampled in µm⁻¹ units) falls on the panel."""
    on_panel = float(np.sum(np.abs(field) ** 2)) * model.pitch_um**2
    if on_panel < MIN_POWER_ON_PANEL:
        w, h = model.aperture_mm
        raise SlmParameterError(
            f"{what} does not fit the {model.name} panel ({w:.2f} x {h:.2f} mm): only "
            f"{100 * on_panel:.1f} % of its power falls on it"
        )


def _input_for(w0_um: float, input_beam: InputBeam | None) -> InputBeam:
    beam = InputBeam(2.5 * w0_um) if input_beam is None else input_beam
    if beam.waist_um <= w0_um:
        raise SlmParameterError(
            f"input beam waist w_in = {beam.waist_um:g} um must exceed the target waist "
            f"w0 = {w0_um:g} um (U/E_in is unbounded otherwise; use w_in ≳ 2 w0)"
        )
    return beam


def petal_hologram(
    l: int,
    w0_um: float,
    model: SLMModel,
    input_beam: InputBeam | None = None,
    relative_phase: float = 0.0,
    carrier: BlazedCarrier | None = None,
    encoding: AmplitudeEncoding | None = None,
    lut: PhaseLUT | None = None,
) -> Hologram:
    """Hologram of the ±l, p = 0 petal target U = (LG_0^{+l} + e^{iα} LG_0^{−l})/√2 at the SLM.

    l: non-zero integer (2|l| petals); w0_um: target waist at the SLM, µm; input_beam: default a
    Gaussian of waist 2.5·w0 (must be wider than w0); relative_phase α: rad (petals at
    (α/2 + kπ)/l); carrier: default period 8 px along +x; encoding, lut: as
    :func:`design_hologram`. Raises SlmParameterError for bad l, w0, input beam or a target
    that does not fit the panel, CarrierError, PhaseStrokeError.
    """
    l = check_l(l)
    w0 = positive_float("w0_um", w0_um)
    alpha = finite_float("relative_phase", relative_phase)
    beam = _input_for(w0, input_beam)
    xx, yy = slm_coordinates(model)
    u = petal_field(l, w0, alpha, xx * model.pitch_um, yy * model.pitch_um)
    _target_on_panel(u, model, f"the petal target (l = {l}, w0 = {w0:g} um)")
    meta = {
        "target": "petal",
        "l": str(l),
        "p": "0",
        "w0_um": f"{w0:g}",
        "relative_phase_rad": f"{alpha:g}",
        "input_waist_um": f"{beam.waist_um:g}",
    }
    return design_hologram(u, model, beam, carrier or BlazedCarrier(), encoding, lut, meta)


def lg_hologram(
    l: int,
    w0_um: float,
    model: SLMModel,
    p: int = 0,
    input_beam: InputBeam | None = None,
    carrier: BlazedCarrier | None = None,
    encoding: AmplitudeEncoding | None = None,
    lut: PhaseLUT | None = None,
) -> Hologram:
    """Hologram of a single LG_p^l mode (e^{ilφ}, the sign of l is the handedness).

    Arguments and errors as :func:`petal_hologram`; p: radial index ≥ 0.
    """
    l = check_l(l)
    w0 = positive_float("w0_um", w0_um)
    beam = _input_for(w0, input_beam)
    xx, yy = slm_coordinates(model)
    u = lg_mode(p, l, w0, xx * model.pitch_um, yy * model.pitch_um)
    _target_on_panel(u, model, f"the LG target (p = {p}, l = {l}, w0 = {w0:g} um)")
    meta = {"target": "lg", "l": str(l), "p": str(p), "w0_um": f"{w0:g}", "input_waist_um": f"{beam.waist_um:g}"}
    return design_hologram(u, model, beam, carrier or BlazedCarrier(), encoding, lut, meta)
