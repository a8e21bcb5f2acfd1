"""Hologram efficiency per candidate probe (paper Sec. 6.3; issue 14).

Reference: the continuous limit of the Arrizón first order for a ±l, p = 0 petal on a
Gaussian input of waist w_in = k·w0 (derived here, facts Sec. 5.4):
η = A²Σ|U|²/(M²Σ|E_in|²), M = max|U/E_in| ⇒ η_petal(l) = A²·|l|!·(q·e/|l|)^{|l|}/(2k²) with
q = 1 − 1/k², and a single ring twice that. It falls with |l| for every l when q·e/2 < 1
(k < 1.94); with the bench's k = 2.5 it rises up to l = 3 and falls after.

Panels are crops of the SDE1024 (0.8π stroke) and PLUTO-2 (2π), so each case is fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from angvel.instrument.errors import ParameterError
from angvel.instrument.optics.errors import CarrierError, PhaseStrokeError, SlmParameterError
from angvel.instrument.optics.probe_holograms import (
    BENCH_MAGNIFICATION,
    ProbeOptics,
    probe_efficiency,
    probe_field,
    probe_field_power,
)
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.relay import FirstOrderRelay, Iris
from angvel.instrument.optics.slm_models import slm_model
from angvel.instrument.sim.beams import (
    LIT_FRACTION,
    FringeBeam,
    ImageBeam,
    PetalBeam,
    RandomPhaseBeam,
    RingBeam,
    SuperpositionBeam,
)
from angvel.instrument.sim.grid import Grid

SDE = slm_model("SDE1024").cropped(512, 512)
PLUTO = slm_model("PLUTO-2").cropped(384, 384)
#: w0 = 40 probe px is 426 µm (47 SDE1024 px) at the SLM with the bench's M.
W0 = 40.0
W0_UM = W0 * 7.637 / BENCH_MAGNIFICATION


def j1_amplitude_factor(stroke: float) -> float:
    return float(special.j1(min(special.jnp_zeros(1, 1)[0], stroke / 2.0)))


def petal_eta_continuous(l: int, k: float, stroke: float) -> float:
    q = 1.0 - 1.0 / (k * k)
    return j1_amplitude_factor(stroke) ** 2 * math.factorial(l) * (q * math.e / l) ** l / (2.0 * k * k)


def optics_for(k: float) -> ProbeOptics:
    return ProbeOptics(input_waist_um=k * W0_UM)


def test_the_bench_maps_the_paper_waist_to_1000_um_at_the_slm():
    report = probe_efficiency(PetalBeam(l=4, w0=93.84), slm_model("SDE1024").cropped(768, 768))
    assert report.slm_waist_um == pytest.approx(1000.0, rel=1e-12)
    assert report.input_waist_um == 2500.0 and report.method == "hologram"
    assert report.hologram is not None and report.hologram.metadata["target"] == "petal"


@pytest.mark.parametrize("model", [SDE, PLUTO], ids=["SDE1024", "PLUTO-2"])
def test_petal_efficiency_falls_as_l_grows_and_matches_the_continuous_limit(model):
    """Sec. 6.3: at a fixed waist and a fixed Gaussian input the efficiency falls with |l|
    (here w_in = 1.5 w0, where it falls from l = 1 on)."""
    etas = [probe_efficiency(PetalBeam(l=l, w0=W0), model, optics_for(1.5)).efficiency for l in range(1, 9)]
    assert all(a > b for a, b in zip(etas, etas[1:]))
    for l, eta in zip(range(1, 9), etas):
        assert eta == pytest.approx(petal_eta_continuous(l, 1.5, model.phase_stroke), rel=0.01)
    assert etas[-1] < 0.1 * etas[0]


def test_with_the_bench_input_the_efficiency_peaks_at_l_3():
    etas = {l: probe_efficiency(PetalBeam(l=l, w0=W0), SDE, optics_for(2.5)).efficiency for l in range(1, 7)}
    assert etas[1] < etas[2] < etas[3] > etas[4] > etas[5] > etas[6]
    for l, eta in etas.items():
        assert eta == pytest.approx(petal_eta_continuous(l, 2.5, SDE.phase_stroke), rel=0.01)


@pytest.mark.parametrize("l", [1, 4, 7])
def test_a_ring_is_twice_as_efficient_as_the_petal_and_superpositions_agree(l):
    optics = optics_for(2.0)
    petal = probe_efficiency(PetalBeam(l=l, w0=W0, phase=0.7), SDE, optics).efficiency
    ring = probe_efficiency(RingBeam(l=l, w0=W0), SDE, optics).efficiency
    assert ring == pytest.approx(2.0 * petal, rel=1e-3)
    sup_ring = SuperpositionBeam(w0=W0, modes=[{"l": l, "weight": 3.0}])
    sup_petal = SuperpositionBeam(w0=W0, modes=[{"l": l}, {"l": -l, "phase": 0.7}])
    assert probe_efficiency(sup_ring, SDE, optics).efficiency == pytest.approx(ring, rel=1e-9)
    assert probe_efficiency(sup_petal, SDE, optics).efficiency == pytest.approx(petal, rel=1e-9)


@pytest.mark.parametrize(
    "beam",
    [
        PetalBeam(l=3, p=1, w0=W0, phase=0.4),
        RingBeam(l=-2, p=2, w0=W0),
        SuperpositionBeam(w0=W0, modes=[{"l": 4}, {"l": -4, "weight": 0.6}, {"l": 1, "weight": 0.3, "phase": 0.5}]),
        FringeBeam(fringe_spacing=17.0, angle=0.6, w0=W0),
    ],
    ids=["petal", "ring", "superposition", "fringe"],
)
def test_the_target_field_has_the_beam_s_intensity_and_power(beam):
    x, y = np.meshgrid(np.arange(-200.0, 201.0), np.arange(-200.0, 201.0))
    field = probe_field(beam, x, y)
    intensity = (field * field.conj()).real
    np.testing.assert_allclose(intensity / intensity.max(), beam.intensity(x, y) / beam.intensity(x, y).max(), atol=1e-9)
    assert intensity.sum() == pytest.approx(probe_field_power(beam), rel=1e-6)  # 1 px samples of a smooth field


def test_an_asymmetric_probe_arrives_at_the_probe_plane_as_designed():
    """Through the optics: gray levels → SLM → Fourier plane → iris → 4f image (inverted by
    180°) at the probe plane. An asymmetric probe shows a wrong inversion or handedness."""
    beam = SuperpositionBeam(w0=W0, modes=[{"l": 3}, {"l": -1, "weight": 0.5, "phase": 1.0}, {"l": 0, "weight": 0.3}])
    optics = optics_for(2.5)
    report = probe_efficiency(beam, SDE, optics, propagate=True)
    assert report.fidelity > 0.99
    assert report.relayed_efficiency == pytest.approx(report.efficiency, rel=0.02)
    holo = report.hologram
    telescope = optics.telescope
    relay = FirstOrderRelay(SDE, optics.input_beam(), telescope, Iris.on_order(holo.carrier, SDE.pitch_um, telescope))
    grid = Grid(161, 161)
    image = relay.propagate(holo.lut.phase(holo.gray)).dmd_intensity(grid)
    x, y = grid.pixel_centres()
    want = beam.intensity(x[None, :], y[:, None])
    assert np.corrcoef(image.ravel(), want.ravel())[0, 1] > 0.99
    flipped = beam.intensity(-x[None, :], y[:, None])  # the mirror image: what a sign error would give
    assert np.corrcoef(image.ravel(), flipped.ravel())[0, 1] < 0.9


def test_fringes_are_made_through_the_carrier():
    report = probe_efficiency(FringeBeam(fringe_spacing=20.0, w0=W0), SDE, optics_for(2.5), propagate=True)
    assert 0.0 < report.efficiency < j1_amplitude_factor(SDE.phase_stroke) ** 2
    assert report.fidelity > 0.99 and report.relayed_efficiency == pytest.approx(report.efficiency, rel=0.02)


def test_a_random_phase_shown_directly_sends_its_lit_fraction_to_the_lit_disc():
    beam = RandomPhaseBeam(seed=3)
    report = probe_efficiency(beam, PLUTO)
    assert report.method == "direct" and report.hologram is None
    x = np.arange(PLUTO.width) - (PLUTO.width - beam.patch_size) // 2 - (beam.patch_size - 1) // 2
    y = np.arange(PLUTO.height) - (PLUTO.height - beam.patch_size) // 2 - (beam.patch_size - 1) // 2
    panel = np.exp(-2 * x**2 / beam.input_waist**2).sum() * np.exp(-2 * y**2 / beam.input_waist**2).sum()
    transmitted = float(np.sum(beam.input_amplitude() ** 2)) / panel  # the aperture's share
    assert report.first_order_efficiency == pytest.approx(transmitted, rel=1e-12)
    # 8-bit quantisation of a 2π LUT costs ~ (π/255)²/3 of the power: the lit share stays
    assert report.lit_fraction == pytest.approx(LIT_FRACTION, abs=2e-3)
    assert report.efficiency == pytest.approx(LIT_FRACTION * transmitted, rel=3e-3)
    assert report.shown_phase.shape == (beam.patch_size, beam.patch_size)
    assert np.all((report.shown_phase >= 0) & (report.shown_phase < 2 * math.pi))


def test_a_random_phase_on_a_limited_stroke_panel_goes_on_a_carrier():
    beam = RandomPhaseBeam(seed=3)
    with pytest.raises(PhaseStrokeError, match=r"spans only 2.513 rad \(0.80π\)"):
        probe_efficiency(beam, SDE, random_phase="direct")
    with pytest.raises(CarrierError, match="use a period <="):
        probe_efficiency(beam, SDE)  # auto → carrier; an 8 px carrier is too long for this speckle
    small = slm_model("SDE1024").cropped(256, 256)
    report = probe_efficiency(beam, small, ProbeOptics(carrier_period_px=4.0), propagate=True)
    assert report.method == "carrier"
    a2 = j1_amplitude_factor(small.phase_stroke) ** 2
    through = float(np.sum(beam.input_amplitude() ** 2))
    xs = np.arange(small.width) - (small.width - 1) / 2
    panel = np.exp(-2 * xs**2 / beam.input_waist**2).sum() ** 2
    assert report.first_order_efficiency == pytest.approx(a2 * through / panel, rel=0.01)
    assert report.efficiency == pytest.approx(report.first_order_efficiency * LIT_FRACTION, rel=3e-3)
    assert report.relayed_efficiency == pytest.approx(report.first_order_efficiency, rel=0.02)
    assert report.fidelity > 0.98


@pytest.mark.parametrize(
    "call,error,match",
    [
        (lambda: probe_efficiency(ImageBeam(np.ones((8, 8))), SDE), SlmParameterError, "has an intensity but no phase"),
        (lambda: probe_efficiency(PetalBeam(l=4, w0=W0), SDE, ProbeOptics(input_waist_um=300.0)), SlmParameterError,
         r"input beam waist w_in = 300 um must exceed the target waist"),
        (lambda: probe_efficiency(PetalBeam(l=8, w0=93.84), SDE), SlmParameterError, r"does not fit the SDE1024\[512x512\] panel.*only 86.9 %"),
        (lambda: probe_efficiency(RandomPhaseBeam(seed=1), SDE, random_phase="maybe"), SlmParameterError, "random_phase must be one of"),
        (lambda: probe_efficiency(RandomPhaseBeam(seed=1, aperture=128.0), slm_model("PLUTO-2").cropped(200, 200)),
         SlmParameterError, r"patch \(257 x 257 SLM px"),
        (lambda: probe_efficiency(PetalBeam(l=4, w0=W0), SDE, "bench"), SlmParameterError, "optics must be a ProbeOptics"),
        (lambda: probe_efficiency(RandomPhaseBeam(seed=1), PLUTO, lut=PhaseLUT.linear(2 * math.pi, 10)), SlmParameterError,
         r"LUT has 1024 levels but PLUTO-2\[384x384\] has 256"),
        (lambda: ProbeOptics(magnification=0.0), ParameterError, "optics.magnification must be > 0, got 0.0"),
        (lambda: ProbeOptics(carrier_period_px=1.0), CarrierError, "carrier.period_px must be >= 2"),
    ],
)
def test_bad_probe_holograms_raise_errors_naming_the_value(call, error, match):
    with pytest.raises(error, match=match):
        call()
