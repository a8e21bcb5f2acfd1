"""SLM facts sheet Sec. 5, checks 4–6 and 8, through the computed optics (SLM → Fourier plane
→ iris around the +1 order → back to the SLM frame, carrier removed, 2× zero padding).

Small panel: a 256 × 256 px crop, target waist w0 = 24 px (w0/Λ = 3 for the 8 px carrier), so
each case takes well under a second. References (analytic overlaps, J1 values) are computed
here with scipy. At w0 = 20 px (w0/Λ = 2.5) every check passes except the ±l balance for
l = 5 on the diagonal carrier (|c−|²/|c+|² = 1.016, limit 1 %): crosstalk from orders 0 and
2 at the iris edge; see docs/slm.md.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from scipy import optimize, special

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.encoding import (
    BesselJ1Encoding,
    PhaseOnlyEncoding,
    SimpleEncoding,
)
from angvel.instrument.optics.fields import InputBeam, gaussian_area_deviation, lg_mode, petal_field
from angvel.instrument.optics.hologram import design_hologram, lg_hologram, petal_hologram, slm_coordinates
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.slm_models import slm_model
from angvel.instrument.optics.relay import FirstOrderRelay, Iris, Telescope4f
from angvel.drivers.slm.simulated import SimulatedSLM

PANEL_2PI = slm_model("PLUTO-2").cropped(256, 256)  # 2π stroke, 8 µm
PANEL_08PI = slm_model("SDE1024").cropped(256, 256)  # 0.8π stroke, 9 µm
W0_PX = 24.0
TELESCOPE = Telescope4f(focal_length_1_mm=200.0, magnification=1.0)
ALPHAS = [0.0, math.pi / 3]
CARRIERS = {"x": BlazedCarrier(8.0, 0.0), "diagonal": BlazedCarrier(8.0, math.pi / 4)}


def first_order(model, hologram, input_beam, theta=None, iris_order=1, response=None):
    """(E1, x, y): the filtered first order in the SLM frame on the padded window (px)."""
    iris = Iris.on_order(hologram.carrier, model.pitch_um, TELESCOPE, order=iris_order)
    relay = FirstOrderRelay(model, input_beam, TELESCOPE, iris)
    if theta is None:
        lut = hologram.lut if response is None else response
        theta = lut.phase(hologram.gray)
    beam = relay.propagate(theta)
    e1, window = beam.slm_field()
    x, y = window.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    return e1, xx, yy, beam.efficiency


def inner(u, e):
    """⟨u, e⟩ = Σ conj(u)·e (np.vdot is slow here for large arrays)."""
    return np.sum(u.conj() * e)


def fidelity(u, e):
    return abs(inner(u, e)) ** 2 / (inner(u, u).real * inner(e, e).real)


@lru_cache(maxsize=None)
def window_coordinates(width: int, height: int):
    """Padded (2×) window coordinates, px, as used by the optics (centred on the axis)."""
    x = np.arange(2 * width) - (2 * width - 1) / 2
    y = (2 * height - 1) / 2 - np.arange(2 * height)
    return np.meshgrid(x, y)


@lru_cache(maxsize=16)
def window_petal(l, alpha, width, height):
    """The target U on the padded window of a width × height panel, px."""
    xx, yy = window_coordinates(width, height)
    return petal_field(l, W0_PX, alpha, xx, yy)


def petal_case(model, l, alpha, carrier, w_in_ratio=2.5, lut=None, quantized=True, encoding=None):
    w0 = W0_PX * model.pitch_um
    beam = InputBeam(w_in_ratio * w0)
    h = petal_hologram(l, w0, model, beam, alpha, carrier, encoding=encoding, lut=lut)
    e1, xx, yy, eta = first_order(model, h, beam, theta=None if quantized else h.theta)
    u = window_petal(l, alpha, model.width, model.height)
    assert u.shape == e1.shape and xx[0, 0] == window_coordinates(model.width, model.height)[0][0, 0]
    return h, e1, u, eta


# -- 4. fidelity -----------------------------------------------------------------------------


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("alpha", ALPHAS, ids=["alpha=0", "alpha=pi/3"])
@pytest.mark.parametrize("carrier", list(CARRIERS.values()), ids=list(CARRIERS))
def test_fidelity_float_phase(l, alpha, carrier):
    h, e1, u, eta = petal_case(PANEL_2PI, l, alpha, carrier, quantized=False)
    assert fidelity(u, e1) >= 0.99
    # efficiency within 5 % of A²Σ|U|²/(M²Σ|E_in|²)
    assert eta == pytest.approx(h.predicted_efficiency, rel=0.05)


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("g2pi", [82.0, 255.0])
def test_fidelity_after_8bit_quantization(l, g2pi):
    lut = PhaseLUT.from_two_pi_level(g2pi)
    carrier = CARRIERS["diagonal" if l % 2 else "x"]
    h, e1, u, eta = petal_case(PANEL_2PI, l, math.pi / 3, carrier, lut=lut)
    assert h.gray.dtype == np.uint8
    assert fidelity(u, e1) >= 0.99
    assert eta == pytest.approx(h.predicted_efficiency, rel=0.05)


@pytest.mark.parametrize("w_in_ratio", [2.0, 3.0])
def test_fidelity_input_waist_range(w_in_ratio):
    for l in (1, 5):
        _, e1, u, _ = petal_case(PANEL_2PI, l, math.pi / 3, CARRIERS["x"], w_in_ratio=w_in_ratio)
        assert fidelity(u, e1) >= 0.99


# -- 8. limited phase stroke (SDE1024: 0.8π) -------------------------------------------------


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5])
def test_limited_stroke_fidelity_and_efficiency(l):
    h, e1, u, eta = petal_case(PANEL_08PI, l, math.pi / 3, CARRIERS["x"])
    assert h.encoding.amplitude_factor == pytest.approx(special.j1(0.4 * math.pi), rel=1e-12)
    assert fidelity(u, e1) >= 0.99
    # same geometry in px on a full-stroke panel of the same pitch
    full_panel = PANEL_08PI.__class__(**{**PANEL_08PI.__dict__, "phase_stroke": 2 * math.pi})
    _, _, _, eta_full = petal_case(full_panel, l, math.pi / 3, CARRIERS["x"])
    expected = (special.j1(0.4 * math.pi) / special.j1(special.jnp_zeros(1, 1)[0])) ** 2
    assert expected == pytest.approx(0.775, abs=0.001)
    assert eta / eta_full == pytest.approx(expected, abs=0.02)


# -- 5. radial purity and handedness ---------------------------------------------------------


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5])
def test_radial_purity_and_relative_phase(l):
    alpha = math.pi / 3
    _, e1, _, _ = petal_case(PANEL_2PI, l, alpha, CARRIERS["diagonal"])
    _, xx, yy, _ = (None, *window_coordinates(256, 256), None)
    norm = math.sqrt(inner(e1, e1).real)
    c = {(p, s): inner(lg_mode(p, s * l, W0_PX, xx, yy), e1) / norm for p in range(6) for s in (1, -1)}
    weights = {k: abs(v) ** 2 for k, v in c.items()}
    p0 = weights[(0, 1)] + weights[(0, -1)]
    assert p0 / sum(weights.values()) >= 0.99
    assert p0 >= 0.99  # also as a fraction of all the first-order power
    assert weights[(0, -1)] / weights[(0, 1)] == pytest.approx(1.0, abs=0.01)
    delta = np.angle(c[(0, -1)] / c[(0, 1)])
    assert abs(math.remainder(delta - alpha, 2 * math.pi)) <= 0.02


@pytest.mark.parametrize("l", [1, 3, -2, -4])
def test_single_lg_mode_keeps_the_sign_of_l(l):
    w0 = W0_PX * PANEL_2PI.pitch_um
    beam = InputBeam(2.5 * w0)
    h = lg_hologram(l, w0, PANEL_2PI, input_beam=beam, carrier=CARRIERS["diagonal"])
    e1, xx, yy, _ = first_order(PANEL_2PI, h, beam)
    norm = inner(e1, e1).real
    plus = abs(inner(lg_mode(0, l, W0_PX, xx, yy), e1)) ** 2 / norm
    minus = abs(inner(lg_mode(0, -l, W0_PX, xx, yy), e1)) ** 2 / norm
    assert plus >= 0.99 and minus < 1e-3
    # the −1 order carries the conjugate field: an iris there gives −l
    e_m, xx, yy, _ = first_order(PANEL_2PI, h, beam, iris_order=-1)
    norm = inner(e_m, e_m).real
    assert abs(inner(lg_mode(0, -l, W0_PX, xx, yy), e_m)) ** 2 / norm >= 0.99


# -- 6. controls: must fall below the threshold by the analytic margins ----------------------


def phase_only_control(l, target_kind):
    """(F, coupling): F normalised to the filtered first order; coupling = |⟨ref, E1⟩|² per
    unit incident power (the phase-only first order before the iris is E_in·e^{iφ}, all of
    the incident power, so the coupling is the analytic overlap of facts Sec. 5.6)."""
    model = PANEL_2PI
    w0 = W0_PX * model.pitch_um
    beam = InputBeam(w0)  # equal waists
    xx, yy = slm_coordinates(model)
    if target_kind == "lg":
        target = lg_mode(0, l, w0, xx * model.pitch_um, yy * model.pitch_um)
    else:
        target = petal_field(l, w0, math.pi / 3, xx * model.pitch_um, yy * model.pitch_um)
    h = design_hologram(target, model, beam, CARRIERS["x"], encoding=PhaseOnlyEncoding())
    e1, wx, wy, _ = first_order(model, h, beam, theta=h.theta)
    ref = lg_mode(0, l, W0_PX, wx, wy) if target_kind == "lg" else petal_field(l, W0_PX, math.pi / 3, wx, wy)
    coupling = abs(inner(ref, e1)) ** 2 / inner(ref, ref).real
    return fidelity(ref, e1), coupling


@pytest.mark.parametrize("l", [1, 2, 3])
def test_phase_only_lg_control(l):
    analytic = special.gamma(l / 2 + 1) ** 2 / math.factorial(l)
    assert analytic == pytest.approx([0.785, 0.500, 0.295][l - 1], abs=1e-3)
    f, coupling = phase_only_control(l, "lg")
    assert coupling == pytest.approx(analytic, abs=0.01)
    # the iris removes high radial orders, so F (per filtered power) is higher, but fails
    assert analytic - 0.01 <= f < 0.99


@pytest.mark.parametrize("l", [1, 2, 3])
def test_binary_phase_petal_control(l):
    analytic = 8 / math.pi**2 * special.gamma(l / 2 + 1) ** 2 / math.factorial(l)
    assert analytic == pytest.approx([0.637, 0.405, 0.239][l - 1], abs=1e-3)
    f, coupling = phase_only_control(l, "petal")
    assert coupling == pytest.approx(analytic, abs=0.01)
    assert analytic - 0.01 <= f < 0.99


@pytest.mark.parametrize("l", [1, 4])
def test_simple_method_is_measurably_worse(l):
    model = PANEL_2PI
    _, e1_j1, u, _ = petal_case(model, l, math.pi / 3, CARRIERS["x"], quantized=False)
    h, e1_s, _, _ = petal_case(model, l, math.pi / 3, CARRIERS["x"], quantized=False, encoding=SimpleEncoding())
    f_j1, f_simple = fidelity(u, e1_j1), fidelity(u, e1_s)
    # prediction from c_1 = sinc(1 − a) on the panel
    w0 = W0_PX * model.pitch_um
    xx, yy = slm_coordinates(model)
    target = petal_field(l, w0, math.pi / 3, xx * model.pitch_um, yy * model.pitch_um)
    e_in = InputBeam(2.5 * w0).amplitude(xx * model.pitch_um, yy * model.pitch_um)
    s = target / e_in
    a = np.abs(s) / np.abs(s).max()
    predicted = fidelity(target, np.sinc(1 - a) * np.exp(1j * np.angle(s)) * e_in)
    # crosstalk of the stronger 0th/2nd orders only lowers it further
    assert predicted - 0.005 <= f_simple <= predicted + 0.001
    assert f_j1 >= 0.99
    assert f_j1 - f_simple > 0.005


# -- imperfections: the input beam and the phase LUT -----------------------------------------


def area_deviation_root(kind, model, w_in):
    """The ellipticity or halo fraction at which the paper's Gaussian-fit area deviation is 7 %."""
    xx, yy = slm_coordinates(model)
    X, Y = xx * model.pitch_um, yy * model.pitch_um

    def deviation(value):
        beam = InputBeam(w_in, ellipticity=value) if kind == "ellipticity" else InputBeam(w_in, halo_fraction=value)
        return gaussian_area_deviation(beam.intensity(X, Y), X[0], Y[:, 0])

    if kind == "ellipticity":
        assert deviation(1.0) == pytest.approx(0.0, abs=1e-9)
        return optimize.brentq(lambda e: deviation(e) - 0.07, 1.0001, 3.0, xtol=1e-6)
    assert deviation(0.0) == pytest.approx(0.0, abs=1e-9)
    return optimize.brentq(lambda e: deviation(e) - 0.07, 1e-3, 0.5, xtol=1e-6)


@pytest.mark.parametrize("kind", ["ellipticity", "halo"])
def test_non_gaussian_input_beam_propagates_as_predicted(kind):
    """A hologram designed for a round Gaussian, lit by a beam with a 7 % area deviation (paper
    Sec. 3.2): the first order becomes U·E_actual/E_assumed (the encoding is linear in E_in)."""
    model = PANEL_2PI if kind == "ellipticity" else slm_model("PLUTO-2").cropped(512, 512)
    w0 = W0_PX * model.pitch_um
    assumed = InputBeam(2.5 * w0)
    value = area_deviation_root(kind, model, 2.5 * w0)
    if kind == "ellipticity":
        actual = InputBeam(2.5 * w0, ellipticity=value)
    else:  # the halo (3 w_in) is wide: a larger panel keeps its edge diffraction out of the iris
        actual = InputBeam(2.5 * w0, halo_fraction=value, halo_waist_ratio=3.0)
    xx, yy = slm_coordinates(model)
    X, Y = xx * model.pitch_um, yy * model.pitch_um
    l, alpha = 4, math.pi / 3
    h = petal_hologram(l, w0, model, assumed, alpha, CARRIERS["x"])
    e1, wx, wy, _ = first_order(model, h, actual)
    f_measured = fidelity(petal_field(l, W0_PX, alpha, wx, wy), e1)
    target = petal_field(l, w0, alpha, X, Y)
    predicted = fidelity(target, target * actual.amplitude(X, Y) / assumed.amplitude(X, Y))
    assert f_measured == pytest.approx(predicted, abs=0.002)
    if kind == "ellipticity":
        assert f_measured < 0.99  # a 7 % elliptical beam spoils the petals


@pytest.mark.parametrize("scale", [0.8, 1.1])
def test_phase_lut_error_propagates_as_predicted(scale):
    """The panel delays `scale` × the calibrated phase: the first order becomes
    J1(scale·f(a))·e^{iφ}·E_in instead of A·a·e^{iφ}·E_in — a different power and a slightly
    distorted amplitude profile."""
    model = PANEL_2PI
    w0 = W0_PX * model.pitch_um
    beam = InputBeam(2.5 * w0)
    l, alpha = 3, math.pi / 3
    h = petal_hologram(l, w0, model, beam, alpha, CARRIERS["x"])
    e1, wx, wy, eta = first_order(model, h, beam, response=h.lut.scaled(scale))
    _, e_ok, u_ok, eta_ok = petal_case(model, l, alpha, CARRIERS["x"])
    f_measured = fidelity(petal_field(l, W0_PX, alpha, wx, wy), e1)
    xx, yy = slm_coordinates(model)
    X, Y = xx * model.pitch_um, yy * model.pitch_um
    target = petal_field(l, w0, alpha, X, Y)
    e_in = beam.amplitude(X, Y)
    s = target / e_in
    a = np.abs(s) / np.abs(s).max()
    f_a = BesselJ1Encoding().depth(a)
    c1_wrong, c1_right = special.j1(scale * f_a), special.j1(f_a)
    predicted_f = fidelity(target, c1_wrong * np.exp(1j * np.angle(s)) * e_in)
    predicted_ratio = np.sum((c1_wrong * e_in) ** 2) / np.sum((c1_right * e_in) ** 2)
    assert abs(predicted_ratio - 1.0) > 0.05  # the error is visible in the power …
    assert eta / eta_ok == pytest.approx(predicted_ratio, rel=0.01)
    assert f_measured == pytest.approx(predicted_f, abs=0.002)  # … and the profile
    assert f_measured < fidelity(u_ok, e_ok)


@pytest.mark.parametrize("scale", [1.0, 0.8])
def test_simulated_slm_matches_the_optics_functions(scale):
    """SimulatedSLM = gray → its own (true) response → the optics; a response that differs
    from the calibration changes the beam."""
    model = PANEL_2PI
    w0 = W0_PX * model.pitch_um
    beam = InputBeam(2.5 * w0)
    h = petal_hologram(2, w0, model, beam, 0.0, CARRIERS["x"])
    iris = Iris.on_order(h.carrier, model.pitch_um, TELESCOPE)
    response = h.lut.scaled(scale)
    with SimulatedSLM(model, beam, TELESCOPE, iris, response=response) as slm:
        slm.show(h)
        e_slm, _ = slm.relayed_beam().slm_field()
        eta = slm.first_order_efficiency()
    e1, _, _, eta_ref = first_order(model, h, beam, response=response)
    np.testing.assert_allclose(e_slm, e1, atol=1e-15)
    assert eta == eta_ref
    if scale != 1.0:
        _, _, _, eta_calibrated = first_order(model, h, beam)
        assert abs(eta / eta_calibrated - 1.0) > 0.05


def test_library_overlap_measures_agree_with_direct_sums():
    from angvel.instrument.optics.fields import mode_coefficients, overlap_fidelity

    xx, yy = window_coordinates(64, 64)
    u = petal_field(3, 8.0, 0.7, xx, yy)
    assert overlap_fidelity(u, 2j * u) == pytest.approx(1.0, abs=1e-12)
    assert overlap_fidelity(lg_mode(0, 3, 8.0, xx, yy), lg_mode(1, 3, 8.0, xx, yy)) < 1e-12
    c = mode_coefficients(u, xx, yy, 8.0, [3, -3], 2)
    assert abs(c[(0, 3)]) ** 2 == pytest.approx(0.5, abs=1e-9)
    assert abs(c[(0, -3)]) ** 2 == pytest.approx(0.5, abs=1e-9)
    assert np.angle(c[(0, -3)] / c[(0, 3)]) == pytest.approx(0.7, abs=1e-9)
    assert abs(c[(1, 3)]) < 1e-9
