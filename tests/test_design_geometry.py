"""Probe geometry measurements of the beam-design study (instrument/design/geometry.py, issue 14):
R_c (paper Sec. 6.1, Fig. 7), near-twin bursts of different |Ω| (Sec. 5, Fig. 6), cw vs ccw."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from angvel.instrument.design import geometry
from angvel.instrument.design.geometry import (
    SYMMETRY_TOL,
    ambiguity_fraction,
    critical_radius,
    direction_symmetry,
    direction_twins,
    mirrored_orbits,
)
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.beams import FringeBeam, ImageBeam, PetalBeam, RingBeam
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.sampler import OrbitSet, sample_orbits
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory
from angvel.instrument.validate.xcorr import normalized_max_xcorr


@pytest.fixture(scope="module")
def paper():
    return load_scene("paper")


@pytest.fixture(scope="module")
def sim(paper):
    return Simulator(paper)


def _orbits(*arcs: tuple[float, float, float, float]) -> OrbitSet:
    """An OrbitSet from (R, D, phi, omega) tuples."""
    a = np.array(arcs, dtype=np.float64).reshape(-1, 4)
    return OrbitSet(R=a[:, 0], D=a[:, 1], phi=a[:, 2], omega=a[:, 3])


def _arc_orbit(arc: ArcTrajectory) -> tuple[float, float, float, float]:
    return (arc.R, arc.D, arc.phi, arc.omega)


def _three_spots() -> ImageBeam:
    """A pattern without any mirror symmetry: three Gaussian spots of unequal brightness at
    unequal angles on a ring of 130 px."""
    xs = np.arange(-300.0, 301.0, 2.0)
    X, Y = np.meshgrid(xs, xs[::-1])
    img = np.zeros_like(X)
    for angle, weight in ((0.0, 1.0), (1.0, 0.6), (2.5, 0.3)):
        img += weight * np.exp(-((X - 130 * math.cos(angle)) ** 2 + (Y - 130 * math.sin(angle)) ** 2) / (2 * 30.0**2))
    return ImageBeam(img, scale=2.0, gaussians=4)


# --- critical radius -----------------------------------------------------------------------------


def test_critical_radius_of_the_paper_scene(sim):
    """Paper Fig. 7 gives R_c ≈ 1000 px; the measurement must give a finite R_c of that order,
    every arc pass through its common point, and at R = 20 000 px (sagitta ≈ 2 px over a 600 px
    crossing) every arc's burst must be its tangent's (R_xy above the threshold)."""
    rc = critical_radius(sim, np.random.default_rng(1), n_points=16)
    assert rc.median is not None and 200.0 < rc.median < 20_000.0
    assert rc.rxy.shape == (16, len(geometry.DEFAULT_RADII))
    assert rc.through_point.all()
    assert np.all(rc.rxy[:, -1] >= rc.threshold)
    assert np.all(rc.rxy <= 1.0 + 1e-12)
    assert rc.n_unresolved == 0 and rc.reason == ""
    resolved = [v for v in rc.point_Rc if v is not None]
    assert rc.median == pytest.approx(float(np.median(resolved)))
    # V is the median |Ω|·R of the training ranges: of order 550 rad/s × 500 px.
    assert 1e5 < rc.speed < 5e5
    # every common point is in the lit region (≥ 10 % of the field's peak, up to the jitter)
    assert np.all(sim.field.sample(rc.x, rc.y) > 0.05 * sim.field.peak)
    js = rc.to_json()
    assert js["median"] == rc.median and len(js["points"]) == 16


def test_critical_radius_is_repeatable_from_the_seed(sim):
    a = critical_radius(sim, np.random.default_rng(7), n_points=3, radii=[200.0, 800.0, 3200.0, 12800.0])
    b = critical_radius(sim, np.random.default_rng(7), n_points=3, radii=[200.0, 800.0, 3200.0, 12800.0])
    c = critical_radius(sim, np.random.default_rng(8), n_points=3, radii=[200.0, 800.0, 3200.0, 12800.0])
    assert np.array_equal(a.rxy, b.rxy) and a.point_Rc == b.point_Rc and a.median == b.median
    assert not np.array_equal(a.x, c.x)


def test_critical_radius_grows_with_the_beam(paper):
    """Physics: if every length (w0, r, grid) is doubled, bursts along a path are the same
    function of path length / 2, so R_c doubles exactly (the sagitta L²/8R must stay a fixed
    fraction of the pattern's features). Doubling w0 alone keeps r, so the blurred pattern's
    features grow a little less than ×2 … its bright region grows ×2: R_c should grow by about
    2× — certainly increase. (The grid is doubled too so that the larger beam is not cropped.)
    Over six seeds of 12 points the ratio measured 1.5 … 5.4: the 12-point median is noisy, so
    the test asks only for a clear increase."""
    big = replace(paper, beam=replace(paper.beam, w0=2 * paper.beam.w0), grid=Grid(2 * paper.grid.width, 2 * paper.grid.height))
    small_rc = critical_radius(Simulator(paper), np.random.default_rng(0), n_points=12)
    big_rc = critical_radius(Simulator(big), np.random.default_rng(0), n_points=12)
    assert small_rc.median is not None and big_rc.median is not None
    assert big_rc.median > 1.2 * small_rc.median


def test_critical_radius_of_a_curve():
    """R_c = the smallest R from which R_xy stays ≥ threshold, linear in R_xy against log R."""
    radii = np.array([100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0])
    ok = np.ones(6, dtype=bool)
    # dips below once more at 800: the last crossing counts; halfway between 800 and 1600 in log R
    rc, why, below = geometry._rc_of_curve(radii, np.array([0.5, 0.97, 0.99, 0.975, 0.985, 0.99]), ok, 0.98)
    assert rc == pytest.approx(math.sqrt(800.0 * 1600.0)) and why == "" and not below
    rc, why, _ = geometry._rc_of_curve(radii, np.array([0.5, 0.9, 0.95, 0.96, 0.97, 0.979]), ok, 0.98)
    assert rc is None and "beyond" in why
    rc, why, below = geometry._rc_of_curve(radii, np.full(6, 0.99), ok, 0.98)
    assert rc == 100.0 and below and "at most" in why
    # a radius whose pass misses the point is left out: the dip at 800 is ignored
    skip = ok.copy()
    skip[3] = False
    rc, _, _ = geometry._rc_of_curve(radii, np.array([0.5, 0.97, 0.99, 0.2, 0.985, 0.99]), skip, 0.98)
    assert rc == pytest.approx(math.exp(math.log(200.0) + 0.5 * math.log(2.0)))


# --- ambiguity ---------------------------------------------------------------------------------


def test_batched_correlations_are_eq2(sim, paper):
    """The batched FFT path gives, for each test orbit, the largest Eq. 2 correlation over the
    library orbits of different |Ω| — checked against normalized_max_xcorr on the untrimmed
    bursts, pair by pair."""
    test = sample_orbits(paper, 10, np.random.default_rng(21))
    library = sample_orbits(paper, 40, np.random.default_rng(22))
    amb = ambiguity_fraction(sim, test, library, omega_gap=0.2, threshold=0.98)
    t_b = sim.clean_power_batch(test)
    l_b = sim.clean_power_batch(library)
    for k in range(len(test)):
        om = abs(test.omega[k])
        cands = [j for j in range(len(library)) if abs(abs(library.omega[j]) - om) > 0.2 * om]
        brute = max(normalized_max_xcorr(t_b[k], l_b[j]) for j in cands)
        assert amb.max_correlation[k] == pytest.approx(brute, abs=1e-6)
        assert amb.twin_index[k] in cands
    assert amb.count == int(np.sum(amb.max_correlation >= 0.98))
    assert amb.fraction == pytest.approx(amb.count / 10)


def test_a_set_against_itself(sim, paper):
    """No orbit is its own twin (its |Ω| does not differ), however small omega_gap; and the same
    set with Ω nudged by 1 ppm (the bursts then differ by a time scale of 1e-6) is a twin of
    every orbit as soon as omega_gap is below the nudge."""
    test = sample_orbits(paper, 40, np.random.default_rng(31))
    self_amb = ambiguity_fraction(sim, test, test, omega_gap=1e-9)
    assert np.all(self_amb.twin_index != np.arange(40))
    assert np.all(self_amb.max_correlation < 1.0 - 1e-9)
    assert self_amb.count > 0  # near-twins among the others (the paper scene is full of them)
    nudged = replace(test, omega=test.omega * (1.0 + 1e-6))
    amb = ambiguity_fraction(sim, test, nudged, omega_gap=1e-7)
    assert amb.fraction == 1.0
    assert np.all(amb.max_correlation > 0.9999)
    assert np.array_equal(amb.twin_index, np.arange(40))


def test_ambiguity_on_independent_sets(sim, paper):
    test = sample_orbits(paper, 30, np.random.default_rng(41))
    library = sample_orbits(paper, 120, np.random.default_rng(42))
    base = ambiguity_fraction(sim, test, library)
    wide = ambiguity_fraction(sim, test, library, omega_gap=0.5)
    loose = ambiguity_fraction(sim, test, library, threshold=0.95)
    for a in (base, wide, loose):
        assert 0.0 <= a.fraction <= 1.0 and a.n_test == 30 and a.n_library == 120
    assert wide.count <= base.count <= loose.count
    # the worst examples are real: Eq. 2 of the two orbits, |Ω| more than the gap apart
    prev = 1.0
    for w in base.worst:
        tr = ArcTrajectory(**{k: w.test[k] for k in ("R", "D", "phi", "omega")})
        tw = ArcTrajectory(**{k: w.twin[k] for k in ("R", "D", "phi", "omega")})
        direct = normalized_max_xcorr(sim.clean_power(tr)[1], sim.clean_power(tw)[1])
        assert w.correlation == pytest.approx(direct, abs=1e-5)
        assert abs(abs(tw.omega) - abs(tr.omega)) > 0.2 * abs(tr.omega)
        assert w.correlation <= prev
        prev = w.correlation
    js = base.to_json()
    assert js["fraction"] == base.fraction and len(js["max_correlation"]) == 30


def test_fig6_pair(sim):
    """Paper Fig. 6: Ω = 600, R = 426, D = 425, φ = 0.393 vs Ω = 312.5, R = 220, D = 238,
    φ = −0.005 (r = 20, l = 4), said to give almost identical bursts. With the parameters as
    printed their tangent speeds differ 3.7× (255 600 vs 68 750 px/s), so the bursts differ 3.7×
    in duration and Eq. 2 is only ≈ 0.51; with the second Ω set to match the first's tangent speed
    (600·426/220 ≈ 1162 rad/s) the two crossings are near-twins (≈ 0.95)."""
    first = (426.0, 425.0, 0.393, 600.0)
    second = (220.0, 238.0, -0.005, 312.5)
    amb = ambiguity_fraction(sim, _orbits(first), _orbits(second), omega_gap=0.2, threshold=0.98)
    direct = normalized_max_xcorr(sim.clean_power(ArcTrajectory(*first))[1], sim.clean_power(ArcTrajectory(*second))[1])
    assert amb.max_correlation[0] == pytest.approx(direct, abs=1e-6)
    assert direct < 0.9 and amb.count == 0
    matched = (220.0, 238.0, -0.005, 600.0 * 426.0 / 220.0)
    m = ambiguity_fraction(sim, _orbits(first), _orbits(matched), omega_gap=0.2, threshold=0.9)
    assert m.max_correlation[0] > 0.9 and m.count == 1


def test_a_near_twin_by_construction(sim):
    """Two arcs through the same point with the same tangent speed, R = 4000 and 8000 px (both
    beyond R_c, Ω differing 2×), give near-identical bursts: a twin of the first kind of Sec. 6.1."""
    a = ArcTrajectory.through_point(130.0, 0.0, math.pi / 2, 2.5e5, 4000.0)
    b = ArcTrajectory.through_point(130.0, 0.0, math.pi / 2, 2.5e5, 8000.0)
    amb = ambiguity_fraction(sim, _orbits(_arc_orbit(a)), _orbits(_arc_orbit(b)), omega_gap=0.2, threshold=0.98)
    assert amb.count == 1 and amb.fraction == 1.0
    assert amb.max_correlation[0] > 0.999
    assert amb.worst[0].twin["omega"] == pytest.approx(b.omega)


def test_ambiguity_without_candidates(sim):
    """A library whose only orbit has the test's |Ω| offers no candidate: no twin, index −1."""
    orbit = (400.0, 450.0, 0.6, 500.0)
    amb = ambiguity_fraction(sim, _orbits(orbit), _orbits((380.0, 430.0, 0.62, 500.0)))
    assert amb.count == 0 and amb.twin_index[0] == -1 and amb.worst == ()
    assert amb.to_json()["max_correlation"] == [None]


@pytest.mark.slow
def test_ambiguity_of_the_paper_scene_is_fast(sim, paper):
    """300 test × 2000 library bursts in well under a minute on one core."""
    import time

    r1, r2 = np.random.default_rng(5).spawn(2)
    test = sample_orbits(paper, 300, r1)
    library = sample_orbits(paper, 2000, r2)
    t0 = time.perf_counter()
    amb = ambiguity_fraction(sim, test, library)
    assert time.perf_counter() - t0 < 40.0
    assert amb.n_test == 300 and 0.0 <= amb.fraction <= 1.0


# --- direction ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "beam",
    [PetalBeam(4, 0, 93.84), PetalBeam(4, 0, 93.84, phase=0.7), RingBeam(4, 0, 93.84), FringeBeam(30.0, angle=0.3)],
    ids=["petal", "rotated-petal", "ring", "fringe"],
)
def test_symmetric_beams_cannot_tell_direction(beam, paper):
    d = direction_symmetry(beam, paper.grid)
    assert not d.distinguishable and d.correlation > 1.0 - 1e-9 and "mirror-symmetric" in d.reason
    # the axis found is a true mirror axis: I(M x) = I(x)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-250, 250, size=(2, 2000))
    mx, my = d.reflect(x, y)
    assert np.allclose(beam.intensity(mx, my), beam.intensity(x, y), atol=1e-9)
    assert d.to_json()["distinguishable"] is False


def test_rotated_petal_axis(paper):
    """PetalBeam phase α rotates the petals by α/(2l): the mirror axes follow, at α/8 + kπ/8."""
    d = direction_symmetry(PetalBeam(4, 0, 93.84, phase=0.7), paper.grid)
    k = (d.axis_angle - 0.7 / 8) / (math.pi / 8)
    assert k == pytest.approx(round(k), abs=1e-6)


@pytest.mark.parametrize(
    "beam, step",
    [(_three_spots(), 3), (ImageBeam(np.random.default_rng(3).uniform(size=(24, 24)), scale=12.0), 1)],
    ids=["three-spots", "random-image"],
)
def test_asymmetric_patterns_can_tell_direction(beam, step, paper):
    """An asymmetric pattern is distinguishable, and no mirror axis beats the one found (brute
    force on the grid's pixels, every ``step``-th: the smooth spots allow 3 px, the random
    image's bilinear kinks need every pixel for the Cartesian sum to agree within 2e-3)."""
    d = direction_symmetry(beam, paper.grid)
    assert d.distinguishable and d.correlation < 1.0 - SYMMETRY_TOL
    assert d.asymmetry == pytest.approx(math.sqrt(2 * (1 - d.correlation)))
    x, y = paper.grid.pixel_centres()
    X, Y = np.meshgrid(x[::step], y[::step])
    inside = np.hypot(X - d.centre[0], Y - d.centre[1]) < d.radius
    X, Y = X[inside], Y[inside]
    base = beam.intensity(X, Y)
    best = 0.0
    for alpha in np.linspace(0.0, math.pi, 45, endpoint=False):
        mx, my = geometry._reflect(X, Y, d.centre, float(alpha))
        m = beam.intensity(mx, my)
        c = float(np.dot(base, m) / math.sqrt(np.dot(base, base) * np.dot(m, m)))
        assert c <= d.correlation + 2e-3
        best = max(best, c)
    assert best > d.correlation - 0.05  # and the scan comes near the polar optimum (4° steps)


def test_direction_twins(sim, paper):
    """For the petal beam the reversed burst of every orbit is the burst of its mirror orbit
    (up to the sampling phase); mirrored through an axis that is not a symmetry axis (π/16,
    between two) it is not; for three unequal spots some orbits' bursts tell the direction."""
    test = sample_orbits(paper, 20, np.random.default_rng(9))
    tw = direction_twins(sim, test)
    assert tw.fraction == 1.0 and tw.correlations.min() > 0.99 and tw.n_used == 20
    sym = direction_symmetry(paper.beam, paper.grid)
    wrong = direction_twins(sim, test, symmetry=replace(sym, axis_angle=math.pi / 16))
    assert wrong.fraction < 1.0 and np.median(wrong.correlations) < np.median(tw.correlations)
    spots = direction_twins(Simulator(replace(paper, beam=_three_spots())), test)
    assert spots.fraction < 1.0 and spots.correlations.min() < 0.95
    assert tw.to_json()["fraction"] == 1.0


def test_mirrored_orbits_are_mirror_images():
    orbits = _orbits((300.0, 400.0, 0.5, 200.0), (500.0, 450.0, 1.0, -300.0))
    m = mirrored_orbits(orbits, (0.0, 0.0), 0.0)  # the x axis: φ → −φ
    assert np.allclose(m.phi, -orbits.phi) and np.allclose(m.D, orbits.D)
    assert np.array_equal(m.R, orbits.R) and np.array_equal(m.omega, orbits.omega)


# --- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), True, "0.9"])
def test_threshold_is_checked(bad, sim, paper):
    orbits = _orbits((400.0, 450.0, 0.6, 500.0))
    with pytest.raises(ParameterError, match="threshold"):
        critical_radius(sim, np.random.default_rng(0), n_points=1, threshold=bad)
    with pytest.raises(ParameterError, match="threshold"):
        ambiguity_fraction(sim, orbits, orbits, threshold=bad)
    with pytest.raises(ParameterError, match="threshold"):
        direction_twins(sim, orbits, threshold=bad)


def test_bad_arguments_are_refused_by_name(sim, paper):
    orbits = _orbits((400.0, 450.0, 0.6, 500.0))
    empty = _orbits()
    rng = np.random.default_rng(0)
    for n in (0, -3, 2.5, True):
        with pytest.raises(ParameterError, match="n_points"):
            critical_radius(sim, rng, n_points=n)
    for bad_rng in (0, None, np.random.RandomState(0)):
        with pytest.raises(ParameterError, match="rng"):
            critical_radius(sim, bad_rng, n_points=1)
    for radii in ([100.0], [300.0, 200.0], [-1.0, 100.0], [[100.0, 200.0]], [100.0, float("inf")]):
        with pytest.raises(ParameterError, match="radii"):
            critical_radius(sim, rng, n_points=1, radii=radii)
    for speed in (0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError, match="speed"):
            critical_radius(sim, rng, n_points=1, speed=speed)
    with pytest.raises(ParameterError, match="source"):
        critical_radius(object(), rng, n_points=1)
    for gap in (0.0, -0.1, float("inf")):
        with pytest.raises(ParameterError, match="omega_gap"):
            ambiguity_fraction(sim, orbits, orbits, omega_gap=gap)
    with pytest.raises(ParameterError, match="test"):
        ambiguity_fraction(sim, empty, orbits)
    with pytest.raises(ParameterError, match="library"):
        ambiguity_fraction(sim, orbits, empty)
    with pytest.raises(ParameterError, match="library"):
        ambiguity_fraction(sim, orbits, [1, 2, 3])
    with pytest.raises(ParameterError, match="test"):
        direction_twins(sim, empty)
    for tol in (0.0, 1.0, -1e-3):
        with pytest.raises(ParameterError, match="tol"):
            direction_symmetry(paper.beam, paper.grid, tol=tol)
    # a library that never reaches the grid has no burst to compare
    far = _orbits((50.0, 5000.0, 0.5, 500.0))
    with pytest.raises(ParameterError, match="library"):
        ambiguity_fraction(sim, orbits, far)
