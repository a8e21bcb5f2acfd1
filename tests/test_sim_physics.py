"""Physics checks of the simulator against the paper (Sec. 2, Eq. 1, Figs. 2, 6, 7)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from angvel.instrument.sim.beams import PetalBeam, RingBeam
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.particle import Particle, blur_by_disc, blur_by_disc_naive, disc_kernel
from angvel.instrument.sim.field import build_field
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory, LineTrajectory
from angvel.instrument.validate.xcorr import normalized_max_xcorr


def modulation_frequency(signal: np.ndarray, fs: float) -> float:
    """Frequency of a periodic signal from its interpolated mean crossings (upward only)."""
    v = signal - signal.mean()
    up = np.nonzero((v[:-1] < 0) & (v[1:] >= 0))[0]
    t = (up + (-v[up]) / (v[up + 1] - v[up])) / fs
    return (t.size - 1) / (t[-1] - t[0])


@pytest.mark.parametrize("l", [1, 2, 4, 7])
@pytest.mark.parametrize("omega", [50.0, 250.0, 1000.0])
def test_concentric_orbit_modulates_at_l_omega_over_pi(quiet_paper_scene, l, omega):
    beam = PetalBeam(l=l, p=0, w0=93.84)
    scene = replace(quiet_paper_scene, beam=beam)
    sim = Simulator(scene)
    R = beam.ring_radius
    transit = sim.transit(ArcTrajectory(R=R, D=0.0, phi=0.0, omega=omega), noise=False)
    assert transit.grid_pass.full_orbit
    f = modulation_frequency(transit.signal, scene.fs)
    expected = abs(l) * omega / math.pi  # Ω = Δφ·f_mod with Δφ = π/|l|
    assert f == pytest.approx(expected, rel=0.005)


@pytest.mark.parametrize("l", [1, 2, 3, 4, 5, 6, 20, -3])
def test_petal_beam_has_2l_petals(l):
    beam = PetalBeam(l=l, p=0, w0=50.0)
    theta = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    rho = beam.ring_radius
    I = beam.intensity(rho * np.cos(theta), rho * np.sin(theta))
    is_peak = (I > np.roll(I, 1)) & (I >= np.roll(I, -1))
    assert np.count_nonzero(is_peak) == 2 * abs(l)
    assert I.max() == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("l,w0", [(1, 10.0), (4, 93.84), (9, 30.0), (20, 5.0)])
def test_ring_radius_of_single_lg_mode(l, w0):
    beam = RingBeam(l=l, p=0, w0=w0)
    rho = np.linspace(0, 4 * w0 * math.sqrt(abs(l)), 400001)
    I = beam.intensity(rho, np.zeros_like(rho))
    assert rho[np.argmax(I)] == pytest.approx(w0 * math.sqrt(abs(l) / 2), rel=1e-4)
    assert I.max() == pytest.approx(1.0, rel=1e-9)


def test_higher_radial_order_has_p_plus_one_rings():
    beam = RingBeam(l=2, p=2, w0=40.0)
    rho = np.linspace(0, 400, 200001)
    I = beam.intensity(rho, np.zeros_like(rho))
    peaks = np.nonzero((I[1:-1] > I[:-2]) & (I[1:-1] >= I[2:]))[0]
    assert peaks.size == 3
    assert I.max() == pytest.approx(1.0, rel=1e-6)


def test_disc_kernel_area_and_binary():
    k = disc_kernel(20.0)
    assert k.sum() == pytest.approx(math.pi * 400, rel=2e-4)
    kb = disc_kernel(20.0, "binary")
    assert set(np.unique(kb)) == {0.0, 1.0}
    assert kb.sum() == pytest.approx(math.pi * 400, rel=0.01)
    small = disc_kernel(0.3)
    assert small.sum() == pytest.approx(math.pi * 0.09, rel=0.01)


def test_blurred_field_equals_brute_force_sum(paper_sim):
    fld = paper_sim.field
    x, y = fld.grid.pixel_centres()
    intensity = fld.beam.intensity(x[np.newaxis, :], y[:, np.newaxis])
    kernel = disc_kernel(fld.particle.radius, fld.particle.kernel)
    rng = np.random.default_rng(11)
    rows = np.concatenate([rng.integers(0, fld.grid.height, 60), [0, fld.grid.height - 1, 5]])
    cols = np.concatenate([rng.integers(0, fld.grid.width, 60), [0, fld.grid.width - 1, 7]])
    # Points near the bright ring, where the relative check is meaningful.
    r0, c0 = fld.grid.to_index(np.array([132.7, -94.0, 0.0]), np.array([0.0, 94.0, 132.7]))
    rows = np.concatenate([rows, np.rint(r0).astype(int)])
    cols = np.concatenate([cols, np.rint(c0).astype(int)])
    ref = blur_by_disc_naive(intensity, kernel, rows, cols)
    got = fld.values[rows, cols]
    assert np.max(np.abs(got - ref)) <= 1e-12 * fld.peak
    lit = ref > 1e-6 * fld.peak
    assert lit.sum() >= 10
    assert np.max(np.abs(got[lit] - ref[lit]) / ref[lit]) <= 1e-9


def test_blurred_field_brute_force_small_grid_binary_kernel():
    grid = Grid(width=121, height=97)
    beam = PetalBeam(l=3, p=1, w0=20.0)
    particle = Particle(radius=6.5, kernel="binary")
    fld = build_field(beam, particle, grid)
    x, y = grid.pixel_centres()
    intensity = beam.intensity(x[np.newaxis, :], y[:, np.newaxis])
    kernel = disc_kernel(6.5, "binary")
    rr, cc = np.meshgrid(np.arange(0, 97, 3), np.arange(0, 121, 3), indexing="ij")
    ref = blur_by_disc_naive(intensity, kernel, rr.ravel(), cc.ravel())
    got = fld.values[rr.ravel(), cc.ravel()]
    lit = ref > 1e-6 * fld.peak
    assert np.max(np.abs(got[lit] - ref[lit]) / ref[lit]) <= 1e-9


def test_interpolation_between_grid_points_matches_supersampled_reference():
    """Bilinear sampling of the px grid vs the convolution computed on a 4x finer grid."""
    w0, r, S = 93.84, 20.0, 4
    beam = PetalBeam(l=4, p=0, w0=w0)
    coarse = build_field(beam, Particle(r), Grid(width=520, height=520))
    fine_n = 520 * S
    xf = (np.arange(fine_n) - (fine_n - 1) / 2) / S  # fine pixel centres, coarse px
    intensity = beam.intensity(xf[np.newaxis, :], xf[::-1, np.newaxis])
    fine = blur_by_disc(intensity, disc_kernel(r * S)) / (S * S)
    rng = np.random.default_rng(3)
    idx = rng.integers(S * 40, fine_n - S * 40, size=(4000, 2))
    px = xf[idx[:, 1]]
    py = xf[::-1][idx[:, 0]]
    got = coarse.sample(px, py)
    ref = fine[idx[:, 0], idx[:, 1]]
    assert np.max(np.abs(got - ref)) <= 0.005 * coarse.peak


def test_pixel_snap_samples_whole_pixels(paper_sim):
    fld = paper_sim.field
    x = np.array([10.3, -57.6, 120.49])
    y = np.array([4.6, 80.2, -33.5])
    snapped = fld.sample(x, y, snap=True)
    # pixel centres of this even-sized grid sit at half-integers
    row, col = fld.grid.to_index(x, y)
    expected = fld.values[np.rint(row).astype(int), np.rint(col).astype(int)]
    np.testing.assert_array_equal(snapped, expected)
    assert not np.allclose(snapped, fld.sample(x, y))


def test_signal_is_proportional_to_blurred_intensity_along_the_path(paper_sim):
    traj = ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=250)
    tr = paper_sim.transit(traj, noise=False)
    t = np.arange(tr.n_samples) / tr.fs
    t[-1] = min(t[-1], tr.duration)
    x, y = traj.positions(tr.grid_pass, t)
    assert np.all(paper_sim.scene.grid.contains(x, y + 0.0) | (np.abs(t - tr.duration) < 1e-9))
    np.testing.assert_allclose(tr.signal, paper_sim.field.sample(x, y), rtol=1e-12, atol=1e-12)
    # entry and exit lie on the grid's rim
    g = paper_sim.scene.grid
    xe, ye = traj.positions(tr.grid_pass, np.array([tr.duration]))
    for xi, yi in ((x[0], y[0]), (xe[0], ye[0])):
        on_rim = math.isclose(abs(float(xi)), g.half_width, abs_tol=1e-6) or math.isclose(
            abs(float(yi)), g.half_height, abs_tol=1e-6
        )
        assert on_rim


# --- Eq. 2 on the paper's figures ----------------------------------------------------------
# The values are what this simulator gives (paper scene, noise-free, petals at φ = kπ/4);
# docs/simulator.md discusses where and why they differ from the paper's words.


def _sig(sim, **kw):
    return sim.transit(ArcTrajectory(**kw), noise=False).signal


def test_fig2_trio_is_dissimilar(paper_sim):
    s = [
        _sig(paper_sim, R=400, D=d, phi=p, omega=250)
        for d, p in [(340.3, -0.178), (367.7, -0.205), (396.6, -0.88)]
    ]
    got = [normalized_max_xcorr(s[i], s[j]) for i, j in [(0, 1), (0, 2), (1, 2)]]
    np.testing.assert_allclose(got, [0.9113, 0.7950, 0.8086], atol=1e-3)


def test_fig6_pair(paper_sim, quiet_paper_scene):
    as_captioned = normalized_max_xcorr(
        _sig(paper_sim, R=426, D=425, phi=0.393, omega=600),
        _sig(paper_sim, R=220, D=238, phi=-0.005, omega=312.5),
    )
    # With the two Ω exchanged the tangential speeds ΩR agree (133 000 px/s): then the
    # bursts are the near-copies the paper describes.
    exchanged = normalized_max_xcorr(
        _sig(paper_sim, R=426, D=425, phi=0.393, omega=312.5),
        _sig(paper_sim, R=220, D=238, phi=-0.005, omega=600),
    )
    rotated = Simulator(replace(quiet_paper_scene, beam=PetalBeam(4, 0, 93.84, phase=math.pi)))
    exchanged_rotated = normalized_max_xcorr(
        _sig(rotated, R=426, D=425, phi=0.393, omega=312.5),
        _sig(rotated, R=220, D=238, phi=-0.005, omega=600),
    )
    assert as_captioned == pytest.approx(0.5073, abs=1e-3)
    assert exchanged == pytest.approx(0.9520, abs=1e-3)
    assert exchanged_rotated == pytest.approx(0.9991, abs=1e-3)


FIG7_RADII = [200, 260, 400, 900, 1210, 2000, 5000]


def fig7_curve(sim, rho, angle, heading, speed=1e5, radii=FIG7_RADII):
    x0, y0 = rho * math.cos(angle), rho * math.sin(angle)
    line = sim.transit(LineTrajectory(x0, y0, heading, speed), noise=False).signal
    return [
        normalized_max_xcorr(
            sim.transit(ArcTrajectory.through_point(x0, y0, heading, speed, R), noise=False).signal,
            line,
        )
        for R in radii
    ]


def test_fig7_arcs_approach_their_tangent(paper_sim):
    # Common point (50 px, 5π/16) of Fig. 7a; the tangent is taken azimuthal there.
    curve = fig7_curve(paper_sim, 50.0, 5 * math.pi / 16, 5 * math.pi / 16 + math.pi / 2)
    np.testing.assert_allclose(
        curve, [0.8291, 0.8191, 0.8840, 0.9593, 0.9749, 0.9897, 0.9982], atol=2e-3
    )
    # R_xy → 1 as R → ∞, and crosses 0.98 between R = 1210 and 2000 px (paper: R_c ≈ 1000 px).
    assert curve[-1] > curve[-2] > curve[-3] > curve[-4]
    assert curve[4] < 0.98 < curve[5]


def test_line_is_the_limit_of_large_arcs(paper_sim):
    x0, y0, heading, v = 30.0, -20.0, 0.7, 2e5
    line = paper_sim.transit(LineTrajectory(x0, y0, heading, v), noise=False).signal
    arc = paper_sim.transit(ArcTrajectory.through_point(x0, y0, heading, v, 1e7), noise=False).signal
    assert normalized_max_xcorr(arc, line) > 0.99999
