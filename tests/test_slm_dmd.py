"""The simulated beam at the DMD (SLM facts sheet Sec. 5, checks 7 and 9): petal geometry,
4f imaging (scale f2/f1, 180° rotation), defocus, and the hand-off to angvel.instrument.sim.

Everything goes through SimulatedSLM: gray frame → true phase → Fourier plane → iris → DMD.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from angvel.instrument.sim.beams import PetalBeam
from angvel.instrument.sim.grid import Grid

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.errors import RelayError
from angvel.instrument.optics.fields import InputBeam, lg_mode, petal_field
from angvel.instrument.optics.hologram import design_hologram, lg_hologram, petal_hologram, slm_coordinates
from angvel.instrument.optics.slm_models import slm_model
from angvel.instrument.optics.relay import Iris, Telescope4f
from angvel.drivers.slm.simulated import SimulatedSLM

CARRIER = BlazedCarrier(8.0, 0.0)
PANEL = slm_model("SDE1024").cropped(384, 384)  # 9 µm, 0.8π stroke
W_SLM_PX = 36.0
DMD = Grid(480, 480)  # 7.637 µm
W_DMD_PX = 60.0


def inner(u, e):
    """⟨u, e⟩ = Σ conj(u)·e."""
    return np.sum(u.conj() * e)


def bench(model, w_slm_um, w_dmd_px, grid, defocus_mm=0.0, carrier=CARRIER, iris_order=1):
    m = w_dmd_px * grid.pixel_pitch_um / w_slm_um
    telescope = Telescope4f(focal_length_1_mm=200.0, magnification=m, defocus_mm=defocus_mm)
    iris = Iris.on_order(carrier, model.pitch_um, telescope, order=iris_order)
    return SimulatedSLM(model, InputBeam(2.5 * w_slm_um), telescope, iris), telescope


def dmd_image(hologram, w_slm_um, w_dmd_px=W_DMD_PX, grid=DMD, **kw):
    slm, telescope = bench(hologram.model, w_slm_um, w_dmd_px, grid, **kw)
    with slm:
        slm.show(hologram)
        return slm.dmd_intensity(grid), slm.dmd_beam(grid)


def ring_profile(beam, radius, n=4096):
    phi = np.arange(n) * 2 * np.pi / n
    return phi, beam.intensity(radius * np.cos(phi), radius * np.sin(phi))


def circular_peaks(values, prominence):
    """Indices of local maxima of a periodic sequence with at least ``prominence``."""
    n = values.size
    ext = np.concatenate([values, values, values])
    peaks, _ = signal.find_peaks(ext, prominence=prominence)
    return np.unique(peaks[(peaks >= n) & (peaks < 2 * n)] - n)


# -- 7. geometry -----------------------------------------------------------------------------


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5])
def test_petals_at_the_dmd(l):
    alpha = math.pi / 3
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(l, w_slm, PANEL, relative_phase=alpha, carrier=CARRIER)
    image, beam = dmd_image(h, w_slm)
    # 2|l| maxima on the ring r = w√(|l|/2), at (α/2 + kπ)/l ± 1°, visibility > 0.95
    r_max = W_DMD_PX * math.sqrt(l / 2)
    phi, ring = ring_profile(beam, r_max)
    peaks = circular_peaks(ring, prominence=0.05)
    assert peaks.size == 2 * l
    expected = np.sort(np.mod((alpha / 2 + np.arange(2 * l) * np.pi) / l, 2 * np.pi))
    found = np.sort(phi[peaks])
    assert np.max(np.abs(np.angle(np.exp(1j * (found - expected))))) <= math.radians(1.0)
    visibility = (ring.max() - ring.min()) / (ring.max() + ring.min())
    assert visibility > 0.95
    # radial maximum of the azimuthal mean within 2 % of r_max
    radii = np.linspace(0.3 * r_max, 1.7 * r_max, 701)
    mean = np.array([ring_profile(beam, r, 720)[1].mean() for r in radii])
    assert radii[np.argmax(mean)] == pytest.approx(r_max, rel=0.02)
    # second moment within 2 % of w√((|l|+1)/2) (the whole beam is on the grid)
    x, y = DMD.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    r_rms = math.sqrt(np.sum(image * (xx**2 + yy**2)) / np.sum(image))
    assert r_rms == pytest.approx(W_DMD_PX * math.sqrt((l + 1) / 2), rel=0.02)


def test_paper_beam_at_the_dmd():
    """Paper Sec. 3.1: SDE1024, l = ±4, w0 = 93.84 DMD px on the 986 × 616 paper grid; the
    simulated image matches angvel.instrument.sim's PetalBeam with the same relative phase."""
    model = slm_model("SDE1024")
    grid = Grid(986, 616)
    alpha = math.pi / 3
    h = petal_hologram(4, 1000.0, model, relative_phase=alpha, carrier=CARRIER)
    slm, _ = bench(model, 1000.0, 93.84, grid)
    with slm:
        slm.show(h)
        image = slm.dmd_intensity(grid)
        power = np.sum(np.abs(slm.dmd_field(grid)) ** 2)
        efficiency = slm.first_order_efficiency()
    x, y = grid.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    reference = PetalBeam(l=4, p=0, w0=93.84, phase=alpha).intensity(xx, yy)
    assert np.max(np.abs(image - reference)) < 0.01
    mirrored = PetalBeam(l=4, p=0, w0=93.84, phase=-alpha).intensity(xx, yy)
    assert np.max(np.abs(image - mirrored)) > 0.5  # a flipped frame would be caught
    # all of the first-order power reaches the grid (|u|² is power per DMD pixel)
    assert power == pytest.approx(efficiency, rel=1e-3)
    assert efficiency == pytest.approx(h.predicted_efficiency, rel=0.05)


# -- 9. telescope model ----------------------------------------------------------------------


def test_image_is_inverted_and_scaled_by_f2_over_f1():
    """An off-axis Gaussian target at (x0, y0) on the SLM lands at −M·(x0, y0) on the DMD."""
    model = PANEL
    x0_um, y0_um, w_um = 300.0, 180.0, 250.0
    xx, yy = slm_coordinates(model)
    X, Y = xx * model.pitch_um, yy * model.pitch_um
    target = np.exp(-((X - x0_um) ** 2 + (Y - y0_um) ** 2) / w_um**2)
    h = design_hologram(target, model, InputBeam(1000.0), CARRIER)
    slm, telescope = bench(model, 1000.0 / 2.5, W_DMD_PX, DMD)
    with slm:
        slm.show(h)
        image = slm.dmd_intensity(DMD)
    x, y = DMD.pixel_centres()
    gx, gy = np.meshgrid(x, y)
    spot = np.where(image > 1e-3, image, 0.0)  # leave out the faint crosstalk background
    cx = np.sum(spot * gx) / np.sum(spot)
    cy = np.sum(spot * gy) / np.sum(spot)
    m = telescope.magnification
    assert cx == pytest.approx(-m * x0_um / DMD.pixel_pitch_um, abs=0.2)
    assert cy == pytest.approx(-m * y0_um / DMD.pixel_pitch_um, abs=0.2)


@pytest.mark.parametrize("l", [3, -2])
def test_field_at_the_dmd_is_the_rotated_target(l):
    """E at the DMD equals U(−X/M, −Y/M) (F ≥ 0.99); a 180° rotation keeps the handedness."""
    w_slm = W_SLM_PX * PANEL.pitch_um
    alpha = math.pi / 3
    x, y = DMD.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    for kind in ("petal", "lg"):
        if kind == "petal":
            h = petal_hologram(l, w_slm, PANEL, relative_phase=alpha, carrier=CARRIER)
        else:
            h = lg_hologram(l, w_slm, PANEL, carrier=CARRIER)
        slm, telescope = bench(PANEL, w_slm, W_DMD_PX, DMD)
        with slm:
            slm.show(h)
            field = slm.dmd_field(DMD)
        m_px = telescope.magnification * PANEL.pitch_um / DMD.pixel_pitch_um  # DMD px per SLM px
        if kind == "petal":
            expected = petal_field(l, W_SLM_PX, alpha, -xx / m_px, -yy / m_px)
        else:
            expected = lg_mode(0, l, W_SLM_PX, -xx / m_px, -yy / m_px)
        f = abs(inner(expected, field)) ** 2 / (inner(expected, expected).real * inner(field, field).real)
        assert f >= 0.99
        if kind == "lg":
            same = abs(inner(lg_mode(0, l, W_DMD_PX, xx, yy), field)) ** 2
            other = abs(inner(lg_mode(0, -l, W_DMD_PX, xx, yy), field)) ** 2
            assert other < 1e-3 * same


def test_petals_do_not_rotate_with_defocus():
    """±zR/10 of defocus at the DMD: the petal angles stay (both components share the Gouy
    phase) and the beam grows by √(1 + 0.01)."""
    l, alpha = 4, math.pi / 3
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(l, w_slm, PANEL, relative_phase=alpha, carrier=CARRIER)
    w_dmd_um = W_DMD_PX * DMD.pixel_pitch_um
    z_r_mm = math.pi * w_dmd_um**2 / 0.6328 * 1e-3
    x, y = DMD.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    angles, sizes = [], []
    for dz in (0.0, -z_r_mm / 10, z_r_mm / 10):
        image, beam = dmd_image(h, w_slm, defocus_mm=dz)
        phi, ring = ring_profile(beam, W_DMD_PX * math.sqrt(l / 2))
        peaks = circular_peaks(ring, prominence=0.05)
        assert peaks.size == 2 * l
        angles.append(np.sort(phi[peaks]))
        sizes.append(math.sqrt(np.sum(image * (xx**2 + yy**2)) / np.sum(image)))
    for a in angles[1:]:
        assert np.max(np.abs(np.angle(np.exp(1j * (a - angles[0]))))) <= math.radians(1.0)
    for s in sizes[1:]:
        assert s / sizes[0] == pytest.approx(math.sqrt(1.01), abs=0.002)


# -- the optics are computed: a wrong hologram or a wrong bench gives a wrong beam -----------


def test_wrong_l_gives_wrong_petal_count():
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(3, w_slm, PANEL, carrier=CARRIER)
    _, beam = dmd_image(h, w_slm)
    _, ring = ring_profile(beam, W_DMD_PX * math.sqrt(3 / 2))
    assert circular_peaks(ring, prominence=0.05).size == 6


def test_carrier_that_misses_the_iris_gives_no_beam():
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(4, w_slm, PANEL, carrier=BlazedCarrier(8.0, math.pi / 2))  # along y
    slm, _ = bench(PANEL, w_slm, W_DMD_PX, DMD)  # iris on the x-carrier's +1 order
    with slm:
        slm.show(h)
        assert slm.first_order_efficiency() < 1e-6
        blank = np.zeros(PANEL.shape, dtype=np.uint8)
        slm.show(blank)
        with pytest.raises(RelayError, match="no light"):
            slm.dmd_intensity(DMD)


def test_dmd_beam_is_an_image_beam_on_the_grid():
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(2, w_slm, PANEL, carrier=CARRIER)
    image, beam = dmd_image(h, w_slm)
    x, y = DMD.pixel_centres()
    xx, yy = np.meshgrid(x, y)
    np.testing.assert_allclose(beam.intensity(xx, yy), image, atol=1e-12)
    assert image.max() == 1.0 and image.min() >= 0.0
    assert image.shape == (DMD.height, DMD.width)


def test_matrix_fourier_transform_equals_inverse_fft_on_the_window():
    w_slm = W_SLM_PX * PANEL.pitch_um
    h = petal_hologram(2, w_slm, PANEL, relative_phase=0.4, carrier=BlazedCarrier(9.0, 0.3))
    slm, telescope = bench(PANEL, w_slm, W_DMD_PX, DMD, carrier=BlazedCarrier(9.0, 0.3))
    with slm:
        slm.show(h)
        beam = slm.relayed_beam()
    fp = beam.fourier
    cx, cy, r = beam.iris.slm_frequencies(PANEL.pitch_um, telescope)
    x, y = fp.window.pixel_centres()
    by_mft = fp.filtered_field((cx, cy), r, x, y, defocus_phase_per_nu2=50.0)
    by_fft = fp.window_field((cx, cy), r, defocus_phase_per_nu2=50.0)
    assert np.max(np.abs(by_mft - by_fft)) < 1e-12 * np.max(np.abs(by_fft))
