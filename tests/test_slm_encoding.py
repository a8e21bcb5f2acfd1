"""SLM facts sheet Sec. 5, checks 1–3: inverse maps, the phase → gray map, order powers.

Reference numbers are computed here with scipy.special, independently of angvel.drivers.slm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, special

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.encoding import (
    BesselJ0Encoding,
    BesselJ1Encoding,
    SincEncoding,
    wrap_phase,
)
from angvel.instrument.optics.hologram import display_phase
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.slm_models import slm_model

J1_ARGMAX = special.jnp_zeros(1, 1)[0]  # 1.8412
A_GRID = np.linspace(0.0, 1.0, 10001)


# -- 1. inverse maps -------------------------------------------------------------------------


@pytest.mark.parametrize("stroke", [2 * math.pi, math.pi, 0.8 * math.pi])
def test_j1_inverse_map(stroke):
    enc = BesselJ1Encoding.for_stroke(stroke)
    f_max = min(J1_ARGMAX, stroke / 2)
    A = special.j1(f_max)
    assert enc.amplitude_factor == pytest.approx(A, rel=1e-12)
    f = enc.depth(A_GRID)
    assert np.max(np.abs(special.j1(f) - A * A_GRID)) < 1e-6
    assert f[0] == 0.0
    assert f[-1] == pytest.approx(f_max, abs=1e-3)
    assert np.all(np.diff(f) > 0)


def test_j1_full_stroke_constants():
    enc = BesselJ1Encoding()
    assert enc.depth(np.array([1.0]))[0] == pytest.approx(1.8412, abs=1e-3)
    assert enc.amplitude_factor == pytest.approx(0.5819, abs=1e-4)
    # limited stroke numbers quoted in facts Sec. 1.3
    assert BesselJ1Encoding.for_stroke(math.pi).amplitude_factor == pytest.approx(0.5668, abs=1e-4)
    assert BesselJ1Encoding.for_stroke(0.8 * math.pi).amplitude_factor == pytest.approx(0.5122, abs=1e-4)


def test_j0_inverse_map():
    enc = BesselJ0Encoding()
    f = enc.depth(A_GRID)
    assert np.max(np.abs(special.j0(f) - A_GRID)) < 1e-6
    assert f[-1] == pytest.approx(0.0, abs=1e-9)
    assert f[0] == pytest.approx(2.4048, abs=1e-3)
    assert np.all(np.diff(f) < 0)


def test_sinc_inverse_map():
    enc = SincEncoding()
    f = enc.depth(A_GRID)
    assert np.max(np.abs(np.sinc(1.0 - f) - A_GRID)) < 1e-6
    assert f[0] == 0.0 and f[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(f) > 0)
    # limited stroke: f <= Δ/2π, A = sinc(1 − Δ/2π) (0.637 for π, 0.505 for 0.8π)
    assert SincEncoding.for_stroke(math.pi).amplitude_factor == pytest.approx(0.637, abs=1e-3)
    assert SincEncoding.for_stroke(0.8 * math.pi).amplitude_factor == pytest.approx(0.505, abs=1e-3)


# -- 2. the phase → gray map -----------------------------------------------------------------


def uniform_hologram_phase(model, encoding, a_value, period=8.0, hit_extremes=True):
    """θ of a uniform amplitude on a carrier along x; the offset puts samples at sin φ_c = ±1."""
    # pixel n has x = n − (W−1)/2 (half-integer for even W); choose φ0 so that φ_c = π/2 + 2πn/N
    offset = math.pi / 2 - 2 * math.pi * (0.5 - model.width / 2) / period if hit_extremes else 0.0
    a = np.full(model.shape, a_value)
    return display_phase(a, np.zeros(model.shape), model, BlazedCarrier(period, 0.0, offset), encoding)


def test_sde1024_frame_is_uint8_at_native_resolution():
    from angvel.instrument.optics.hologram import petal_hologram

    model = slm_model("SDE1024")
    h = petal_hologram(4, 1000.0, model)
    assert h.gray.dtype == np.uint8
    assert h.gray.shape == (768, 1024)
    assert h.lut.stroke == pytest.approx(0.8 * math.pi)


@pytest.mark.parametrize(
    "lut",
    [PhaseLUT.linear(2 * math.pi), PhaseLUT.from_two_pi_level(82), PhaseLUT.linear(0.8 * math.pi)],
    ids=["g2pi=255", "g2pi=82", "stroke=0.8pi"],
)
def test_type3_gray_span(lut):
    model = slm_model("PLUTO-2").cropped(64, 8)
    enc = BesselJ1Encoding.for_stroke(lut.stroke)
    gray = lut.gray(uniform_hologram_phase(model, enc, 1.0))
    span = int(gray.max()) - int(gray.min())
    expected = round(2 * enc.max_depth * lut.two_pi_level / (2 * math.pi))
    assert abs(span - expected) <= 1
    assert gray.dtype == np.uint8


@pytest.mark.parametrize("g2pi", [82.0, 255.0, 637.5])
def test_phase_gray_round_trip(g2pi):
    rng = np.random.default_rng(12)
    lut = PhaseLUT.from_two_pi_level(g2pi) if g2pi != 637.5 else PhaseLUT.linear(0.8 * math.pi)
    assert lut.two_pi_level == pytest.approx(g2pi)
    theta = rng.uniform(0.0, lut.stroke, 100_000)
    err = lut.phase(lut.gray(theta)) - theta
    assert np.max(np.abs(err)) <= math.pi / g2pi + 1e-12
    if lut.covers_full_cycle():
        theta = rng.uniform(-4 * math.pi, 4 * math.pi, 100_000)
        err = wrap_phase(lut.phase(lut.gray(theta, wrap=True)) - theta)
        assert np.max(np.abs(err)) <= math.pi / g2pi + 1e-12


@pytest.mark.parametrize("lut", [PhaseLUT.linear(2 * math.pi), PhaseLUT.from_two_pi_level(82)])
def test_zero_and_two_pi_share_a_level(lut):
    levels = lut.gray(np.array([0.0, 2 * math.pi, 2 * math.pi - 1e-9, -1e-9]), wrap=True)
    assert set(levels.tolist()) == {0}
    # a full blazed sawtooth (sinc type at a = 1) uses no level at or above 2π
    model = slm_model("PLUTO-2").cropped(64, 8)
    gray = lut.gray(uniform_hologram_phase(model, SincEncoding(), 1.0, hit_extremes=False), wrap=True)
    assert np.all(lut.phase(gray) < 2 * math.pi - 1e-9)


@pytest.mark.parametrize("lut", [PhaseLUT.linear(2 * math.pi), PhaseLUT.linear(0.8 * math.pi)])
def test_gray_map_is_content_independent(lut):
    """A pre-normalised amplitude with max(a) = 0.3 may only use the levels of f_max ± f(0.3)."""
    model = slm_model("PLUTO-2").cropped(64, 64)
    enc = BesselJ1Encoding.for_stroke(lut.stroke)
    f_max = enc.max_depth
    A = special.j1(f_max)
    f03 = optimize.brentq(lambda f: special.j1(f) - A * 0.3, 0.0, f_max, xtol=1e-14)
    yy, xx = np.mgrid[0:64, 0:64]
    a = 0.3 * np.exp(-((xx - 31.5) ** 2 + (yy - 31.5) ** 2) / 400.0)
    a /= a.max() / 0.3
    phi = np.zeros(model.shape)
    carrier = BlazedCarrier(8.0, 0.0, math.pi / 2 - 2 * math.pi * (0.5 - 32) / 8)
    gray = lut.gray(display_phase(a, phi, model, carrier, enc))
    g = lut.two_pi_level / (2 * math.pi)
    lo, hi = round(g * (f_max - f03)), round(g * (f_max + f03))
    assert lo <= gray.min() and gray.max() <= hi
    # the allowed range is actually used (a min/max stretch onto 0..255 would fail the bound)
    assert gray.min() <= lo + 1 and gray.max() >= hi - 1


# -- 3. order powers -------------------------------------------------------------------------


def bessel_order_power(q: int, f: float, N: int, x0: float) -> float:
    k = np.arange(-30, 31)
    return abs(np.sum(special.jv(q + k * N, f) * np.exp(2j * np.pi * k * x0))) ** 2


@pytest.mark.parametrize("N", [4, 5, 8, 16])
@pytest.mark.parametrize("x0", [0.0, 0.5])
def test_order_powers_uniform_amplitude(N, x0):
    model = slm_model("PLUTO-2").cropped(80 * N // math.gcd(80, N), 4)
    W = model.width
    enc = BesselJ1Encoding()
    # carrier phase at pixel n is 2π(n + x0)/N: pixel n sits at x = n − (W−1)/2
    offset = 2 * math.pi * (x0 - (0.5 - W / 2)) / N
    theta = display_phase(np.ones(model.shape), np.zeros(model.shape), model, BlazedCarrier(N, 0.0, offset), enc)
    spectrum = np.abs(np.fft.fft(np.exp(1j * theta[0]))) ** 2
    spectrum /= spectrum.sum()
    f = enc.max_depth
    for q in range(-(N // 2) + 1, N // 2):
        measured = spectrum[(q * W // N) % W]
        assert measured == pytest.approx(bessel_order_power(q, f, N, x0), abs=1e-9)
    assert np.sum(spectrum[np.arange(W) % (W // N) != 0]) < 1e-12  # nothing between orders


def test_order_power_reference_values():
    f = J1_ARGMAX
    assert bessel_order_power(1, f, 4, 0.0) == pytest.approx(0.2322, abs=1e-4)
    assert bessel_order_power(1, f, 4, 0.5) == pytest.approx(0.4648, abs=1e-4)
    for x0 in (0.0, 0.5):
        assert bessel_order_power(1, f, 8, x0) == pytest.approx(0.3385, abs=5e-4)
        assert bessel_order_power(0, f, 8, x0) == pytest.approx(0.0999, abs=5e-4)
