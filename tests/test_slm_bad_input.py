"""Bad input to the SLM package: clear errors of the project's own types naming the value."""

from __future__ import annotations

import math

import numpy as np
import pytest
from angvel.drivers.slm.errors import (
    CarrierError,
    HologramFormatError,
    PhaseStrokeError,
    UnknownSlmModelError,
)
from angvel.drivers.slm.simulated import SimulatedSLM
from angvel.instrument.errors import AngvelError, ParameterError
from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.commands import hologram_command
from angvel.instrument.optics.encoding import (
    BesselJ1Encoding,
    SincEncoding,
    encoding_for_stroke,
)
from angvel.instrument.optics.errors import OpticsError
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.hologram import design_hologram, petal_hologram
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.relay import Iris, Telescope4f
from angvel.instrument.optics.slm_models import slm_model

PANEL = slm_model("PLUTO-2").cropped(256, 256)  # 8 µm, 2π
W0 = 24 * 8.0


def test_error_hierarchy():
    for cls in (CarrierError, HologramFormatError, PhaseStrokeError, UnknownSlmModelError):
        assert issubclass(cls, OpticsError) and issubclass(cls, ParameterError)
    assert issubclass(OpticsError, AngvelError)


@pytest.mark.parametrize("w0", [0.0, -5.0, math.nan, math.inf, "wide"])
def test_bad_waist(w0, tmp_path):
    with pytest.raises(ParameterError, match="w0"):
        petal_hologram(4, w0, PANEL)
    with pytest.raises(ParameterError, match="w0"):
        hologram_command(4, w0, "SDE1024", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("l,match", [(4.5, "4.5"), ("four", "four"), (0, "got 0"), (True, "True")])
def test_bad_l(l, match):
    with pytest.raises(ParameterError, match=rf"l .*{match}"):
        petal_hologram(l, W0, PANEL)


def test_float_integer_l_is_accepted():
    assert petal_hologram(4.0, W0, PANEL).metadata["l"] == "4"


def test_unknown_slm_model(tmp_path):
    with pytest.raises(UnknownSlmModelError, match="'SDE2048'.*SDE1024"):
        slm_model("SDE2048")
    with pytest.raises(UnknownSlmModelError, match="SDE2048"):
        hologram_command(4, 1000.0, "SDE2048", tmp_path / "x.png")


@pytest.mark.parametrize("period", [1.99, 1.0, 0.0, -8.0, math.nan])
def test_carrier_period_below_two_pixels(period):
    with pytest.raises(CarrierError, match="period_px"):
        BlazedCarrier(period)


@pytest.mark.parametrize("period", [2.0, 2.9])
def test_carrier_period_at_the_nyquist_limit(period):
    with pytest.raises(CarrierError, match=rf"period_px = {period:g}.*Nyquist"):
        petal_hologram(1, W0, PANEL, carrier=BlazedCarrier(period))


@pytest.mark.parametrize("period,angle", [(24.0, 0.0), (24.0, math.pi / 4), (64.0, 1.0)])
def test_carrier_that_does_not_separate_the_orders(period, angle):
    with pytest.raises(CarrierError, match=rf"period_px = {period:g} does not separate the orders"):
        petal_hologram(4, W0, PANEL, carrier=BlazedCarrier(period, angle))


def test_separation_depends_on_the_target_bandwidth():
    """The same period is fine for a wide target and refused for a narrow one."""
    petal_hologram(2, W0, PANEL, carrier=BlazedCarrier(12.0))
    with pytest.raises(CarrierError, match="use a period <="):
        petal_hologram(2, W0 / 3, PANEL, carrier=BlazedCarrier(12.0))


def test_input_beam_must_be_wider_than_the_target():
    with pytest.raises(ParameterError, match="w_in = 192 um must exceed"):
        petal_hologram(3, W0, PANEL, input_beam=InputBeam(W0))


def test_target_larger_than_the_panel():
    with pytest.raises(ParameterError, match="does not fit the PLUTO-2"):
        petal_hologram(3, 1000.0, PANEL)


def test_encoding_needing_more_stroke_than_the_slm_has():
    sde = slm_model("SDE1024").cropped(256, 256)
    with pytest.raises(PhaseStrokeError, match="bessel-j0.*0.800π"):
        petal_hologram(2, 24 * 9.0, sde, encoding=encoding_for_stroke("bessel-j0", sde.phase_stroke))
    with pytest.raises(PhaseStrokeError, match="3.6824 rad"):
        petal_hologram(2, 24 * 9.0, sde, encoding=BesselJ1Encoding())


def test_unknown_encoding_name():
    with pytest.raises(ParameterError, match="'arrizon'.*bessel-j1"):
        encoding_for_stroke("arrizon", 2 * math.pi)


@pytest.mark.parametrize("depth", [0.0, -1.0, 1.9, math.nan])
def test_bad_j1_depth(depth):
    with pytest.raises(ParameterError, match="max_depth"):
        BesselJ1Encoding(depth)


def test_bad_sinc_depth():
    with pytest.raises(ParameterError, match="max_depth"):
        SincEncoding(1.5)


def test_amplitude_outside_unit_interval():
    with pytest.raises(ParameterError, match=r"\[0, 1\]"):
        BesselJ1Encoding().depth(np.array([0.2, 1.3]))


def test_bad_luts():
    with pytest.raises(ParameterError, match="increase strictly.*level 2"):
        PhaseLUT(np.array([0.0, 1.0, 1.0, 2.0]))
    with pytest.raises(ParameterError, match="at least 2"):
        PhaseLUT(np.array([0.0]))
    with pytest.raises(ParameterError, match="two_pi_level"):
        PhaseLUT.from_two_pi_level(-3)
    with pytest.raises(ParameterError, match="bit_depth"):
        PhaseLUT.linear(math.pi, bit_depth=17)
    with pytest.raises(PhaseStrokeError, match="wrapped"):
        PhaseLUT.linear(math.pi).gray(np.array([1.0]), wrap=True)
    with pytest.raises(ParameterError, match="levels"):
        design_hologram(
            np.ones(PANEL.shape, complex), PANEL, InputBeam(1000.0), BlazedCarrier(), lut=PhaseLUT.linear(2 * math.pi, 10)
        )


def test_bad_target_arrays():
    with pytest.raises(HologramFormatError, match=r"\(10, 10\)"):
        design_hologram(np.ones((10, 10), complex), PANEL, InputBeam(1000.0), BlazedCarrier())
    target = np.ones(PANEL.shape, complex)
    target[3, 4] = np.nan
    with pytest.raises(ParameterError, match="non-finite"):
        design_hologram(target, PANEL, InputBeam(1000.0), BlazedCarrier())
    with pytest.raises(ParameterError, match="zero everywhere"):
        design_hologram(np.zeros(PANEL.shape, complex), PANEL, InputBeam(1000.0), BlazedCarrier())


def test_target_where_the_input_beam_is_dark():
    xx, yy = np.meshgrid(np.arange(256) - 127.5, 127.5 - np.arange(256))
    target = np.exp(-((xx - 100) ** 2 + yy**2) / 64.0).astype(complex)  # near the right edge
    with pytest.raises(ParameterError, match="dark"):
        design_hologram(target, PANEL, InputBeam(40.0), BlazedCarrier())


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"waist_um": 0.0}, "waist_um"),
        ({"waist_um": 100.0, "halo_fraction": 1.0}, "halo_fraction"),
        ({"waist_um": 100.0, "halo_fraction": -0.1}, "halo_fraction"),
        ({"waist_um": 100.0, "ellipticity": 0.0}, "ellipticity"),
    ],
)
def test_bad_input_beam(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        InputBeam(**kwargs)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"magnification": 0.0}, "magnification"),
        ({"focal_length_1_mm": -1.0}, "focal_length_1_mm"),
        ({"wavelength_um": math.nan}, "wavelength_um"),
        ({"defocus_mm": math.inf}, "defocus_mm"),
    ],
)
def test_bad_telescope(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Telescope4f(**kwargs)


def test_bad_iris_and_response():
    with pytest.raises(ParameterError, match="radius_mm"):
        Iris(1.0, 0.0, 0.0)
    t = Telescope4f()
    iris = Iris.on_order(BlazedCarrier(), PANEL.pitch_um, t)
    with pytest.raises(ParameterError, match="1024 levels"):
        SimulatedSLM(PANEL, InputBeam(500.0), t, iris, response=PhaseLUT.linear(2 * math.pi, 10))


def test_bad_model_crop():
    with pytest.raises(ParameterError, match="larger than the SDE1024"):
        slm_model("SDE1024").cropped(2048, 100)
