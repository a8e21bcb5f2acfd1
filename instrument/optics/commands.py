"""The ``angvel hologram`` command as a function (the CLI wires its options to it).

    angvel hologram --l 4 --w0 1000 --slm SDE1024 --out holo.png

computes the ±l petal hologram for the panel and writes it as an 8-bit PNG of the panel's
resolution, ready to be shown full-screen on the SLM.
"""

from __future__ import annotations

import math
import os

from angvel.instrument.checks import finite_float, positive_float

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.encoding import encoding_for_stroke
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.hologram import Hologram, petal_hologram
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.slm_models import slm_model
from angvel.instrument.optics.hologram_png import write_hologram_png


def hologram_command(
    l: int,
    w0: float,
    slm_name: str,
    out: str | os.PathLike,
    *,
    input_waist: float | None = None,
    relative_phase: float = 0.0,
    carrier_period: float = 8.0,
    carrier_angle_deg: float = 0.0,
    encoding: str = "bessel-j1",
    two_pi_gray: float | None = None,
) -> Hologram:
    """Compute the ±l, p = 0 petal hologram for SLM ``slm_name`` and write it to ``out`` (PNG).

    l: azimuthal index (non-zero integer; 2|l| petals); w0: target waist at the SLM plane, µm
    (the waist at the DMD is M·w0 for a 4f relay of magnification M); slm_name: a model of
    :data:`angvel.instrument.optics.slm_models.SLM_MODELS` (e.g. "SDE1024"); out: PNG path;
    input_waist: waist of the Gaussian beam on the SLM, µm (default 2.5·w0; must exceed w0);
    relative_phase: α, rad (petals at (α/2 + kπ)/l); carrier_period: Λ, SLM px (≥ 2; ≥ 8
    recommended); carrier_angle_deg: direction of the grating vector, degrees from +x;
    encoding: one of :data:`angvel.instrument.optics.encoding.ENCODING_NAMES`; two_pi_gray: gray level of
    a 2π delay if the panel is calibrated that way (default: the model's affine calibration
    with its specified stroke, e.g. 0.8π over 0…255 for the SDE1024).
    Returns the Hologram written. Raises ParameterError subclasses naming the bad value
    (UnknownSlmModelError, CarrierError, PhaseStrokeError, …) and OSError if ``out`` cannot
    be written.
    """
    model = slm_model(slm_name)
    w0_um = positive_float("w0", w0)
    if two_pi_gray is None:
        lut = model.default_lut()
    else:
        lut = PhaseLUT.from_two_pi_level(two_pi_gray, model.bit_depth)
    beam = InputBeam(2.5 * w0_um if input_waist is None else positive_float("input_waist", input_waist))
    angle = math.radians(finite_float("carrier_angle_deg", carrier_angle_deg))
    carrier = BlazedCarrier(period_px=carrier_period, angle=angle)
    hologram = petal_hologram(
        l,
        w0_um,
        model,
        input_beam=beam,
        relative_phase=relative_phase,
        carrier=carrier,
        encoding=encoding_for_stroke(encoding, lut.stroke),
        lut=lut,
    )
    write_hologram_png(hologram, out)
    return hologram
