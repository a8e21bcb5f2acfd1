"""Candidate probes for a beam-design study (issue 14): the coherent LG superposition, the
random-phase (speckle) probe, their scene tables, and the multiplexing of two probes.

References are built here: RingBeam and PetalBeam for the superposition's special cases, the
Gaussian random field's statistics for the random phase, the facts sheets' device numbers for
the multiplexing.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError, SceneError
from angvel.instrument.sim.beams import (
    LIT_FRACTION,
    MAX_MODE_L,
    MAX_MODE_P,
    FringeBeam,
    LGMode,
    PetalBeam,
    RandomPhaseBeam,
    RingBeam,
    SuperpositionBeam,
    random_phase_screen,
)
from angvel.instrument.sim.fieldbank import FieldBank
from angvel.instrument.sim.multiplex import (
    DMD_MAX_PATTERN_RATE_HZ,
    DMD_VIDEO_PORT_PATTERN_RATE_HZ,
    MultiplexedPair,
)
from angvel.instrument.sim.nuisance import Conditions
from angvel.instrument.sim.scene import load_scene, scene_from_dict, scene_toml
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory

W0 = 93.84
#: LG_0^4 + 0.6 LG_0^-4 + 0.3 e^{0.5i} LG_0^1: no mirror line (the l = 1 phase is not a multiple
#: of π/8, see SuperpositionBeam); with all phases 0 the same modes are mirror-symmetric about φ = 0.
ASYMMETRIC = [{"l": 4}, {"l": -4, "weight": 0.6}, {"l": 1, "weight": 0.3, "phase": 0.5}]
REAL = [{"l": 4}, {"l": -4, "weight": 0.6}, {"l": 1, "weight": 0.3}]
#: The paper scene's content hash (also pinned in test_sim_flow.py): new beam kinds leave it alone.
PAPER_HASH = "d06f20dd52594f8f14f487380a9a30198a4d2a98c385d415e168f4c3629d8acb"


def polar(radii: np.ndarray, n_phi: int = 2048) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    rr, pp = np.meshgrid(radii, phi, indexing="ij")
    return rr * np.cos(pp), rr * np.sin(pp), phi


@pytest.fixture(scope="module")
def asymmetric() -> SuperpositionBeam:
    return SuperpositionBeam(w0=W0, modes=ASYMMETRIC)


@pytest.fixture(scope="module")
def speckle() -> RandomPhaseBeam:
    return RandomPhaseBeam(seed=11)


# --- superposition: normalisation and special cases --------------------------------------------


@pytest.mark.parametrize(
    "modes",
    [
        ASYMMETRIC,
        [{"l": 0}, {"l": 1, "weight": 0.5, "phase": 1.0}],
        [{"l": MAX_MODE_L, "p": MAX_MODE_P}, {"l": -MAX_MODE_L, "weight": 0.2}, {"l": 0, "p": MAX_MODE_P, "weight": 0.01}],
        [{"l": 7, "p": 3, "weight": 0.8}, {"l": -2, "p": 5, "weight": 0.4, "phase": 2.0}, {"l": 3, "weight": 0.1}],
    ],
)
def test_superposition_is_peak_normalised_non_negative_and_finite_far_out(modes):
    beam = SuperpositionBeam(w0=40.0, modes=modes)
    x, y, _ = polar(np.linspace(0.0, beam.extent(), 1000), 720)
    intensity = beam.intensity(x, y)
    assert intensity.min() >= 0.0
    assert intensity.max() <= 1.0 + 1e-12
    assert intensity.max() >= 0.999  # the grid comes within ≈ 1e-3 of the peak it found
    far = np.array([beam.extent(), 10 * beam.extent(), 1e7, 1e300])
    out = beam.intensity(far, 0.5 * far)
    assert np.all(np.isfinite(out)) and np.all(out >= 0.0) and np.all(out[1:] == 0.0)
    assert out[0] < 1e-12  # the extent is where the pattern is dark


@pytest.mark.parametrize("l,p", [(1, 0), (-3, 2), (4, 0), (20, 6), (MAX_MODE_L, MAX_MODE_P)])
def test_one_mode_is_the_ring_beam(l, p):
    sup = SuperpositionBeam(w0=W0, modes=[LGMode(l, p, weight=0.7, phase=1.3)])
    ring = RingBeam(l=l, p=p, w0=W0)
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-1.5 * ring.extent(), 1.5 * ring.extent(), (2, 20000))
    np.testing.assert_allclose(sup.intensity(x, y), ring.intensity(x, y), rtol=0, atol=1e-12)
    assert sup.extent() == pytest.approx(ring.extent(), rel=1e-9)
    if p == 0:
        assert sup.petal_radius == pytest.approx(ring.petal_radius, rel=1e-15)


@pytest.mark.parametrize("l,p,alpha", [(4, 0, 0.0), (4, 0, 1.0), (1, 0, 2.5), (7, 3, 0.3), (20, 0, math.pi)])
def test_plus_minus_l_with_equal_weights_is_the_petal_beam(l, p, alpha):
    sup = SuperpositionBeam(w0=W0, modes=[{"l": l, "p": p}, {"l": -l, "p": p, "phase": alpha}])
    petal = PetalBeam(l=l, p=p, w0=W0, phase=alpha)
    rng = np.random.default_rng(6)
    x, y = rng.uniform(-1.2 * petal.extent(), 1.2 * petal.extent(), (2, 20000))
    np.testing.assert_allclose(sup.intensity(x, y), petal.intensity(x, y), rtol=0, atol=1e-12)
    assert sup.gaussians == 2 * l  # the fit's 2|l| slots, as the petal beam's
    if p == 0:
        assert sup.petal_radius == pytest.approx(petal.petal_radius, rel=1e-15)


def test_a_zero_weight_mode_changes_nothing_but_the_description():
    base = SuperpositionBeam(w0=W0, modes=ASYMMETRIC)
    extra = SuperpositionBeam(w0=W0, modes=[*ASYMMETRIC, {"l": 12, "p": 4, "weight": 0.0}])
    x, y, _ = polar(np.linspace(0, 500, 200), 256)
    np.testing.assert_array_equal(extra.intensity(x, y), base.intensity(x, y))
    assert extra.cache_key() == base.cache_key()
    assert extra.petal_radius == base.petal_radius and extra.gaussians == base.gaussians
    assert len(extra.describe()["modes"]) == 4


def mirror_difference(beam, theta: float, radii: np.ndarray) -> float:
    """max |I(r) − I(mirror_θ r)| over a polar grid, the mirror axis at angle θ (rad)."""
    x, y, _ = polar(radii, 240)
    c, s = math.cos(2 * theta), math.sin(2 * theta)
    return float(np.max(np.abs(beam.intensity(x, y) - beam.intensity(c * x + s * y, s * x - c * y))))


def least_mirror_difference(beam, radii: np.ndarray) -> tuple[float, float]:
    """(θ, difference) of the most nearly mirror-symmetric axis: a 2° scan, then a bounded
    refinement around the three best angles (a true mirror line gives ~1e-15 there)."""
    from scipy import optimize

    angles = np.radians(np.arange(0.0, 180.0, 2.0))
    diffs = np.array([mirror_difference(beam, t, radii) for t in angles])
    best = (math.nan, math.inf)
    for t0 in angles[np.argsort(diffs)[:3]]:
        res = optimize.minimize_scalar(lambda t: mirror_difference(beam, t, radii), bounds=(t0 - 0.04, t0 + 0.04),
                                       method="bounded", options={"xatol": 1e-10})
        if res.fun < best[1]:
            best = (float(res.x), float(res.fun))
    return best


def test_the_asymmetric_superposition_has_no_mirror_line(asymmetric):
    """φ → −φ (and every other mirror) changes the pattern: a cw transit and the mirrored ccw
    transit give different bursts, so the probe can tell the sense of rotation (Sec. 5, end)."""
    radii = np.linspace(30, 300, 19)
    assert mirror_difference(asymmetric, 0.0, radii) > 0.05
    assert least_mirror_difference(asymmetric, radii)[1] > 0.02
    # the controls (so the check can fail): a petal beam, and the same three modes with real
    # coefficients, are mirror-symmetric about φ = 0 (f(ρ, −φ) = conj f(ρ, φ)); two modes always
    # have a mirror line (here at φ0 = (α2 − α1)/(l1 − l2) = −0.1 rad), which the search finds
    assert mirror_difference(PetalBeam(l=4, w0=W0), 0.0, radii) < 1e-12
    assert mirror_difference(SuperpositionBeam(w0=W0, modes=REAL), 0.0, radii) < 1e-12
    two = SuperpositionBeam(w0=W0, modes=[{"l": 3, "phase": 0.5}, {"l": -2, "weight": 0.4}])
    theta, diff = least_mirror_difference(two, radii)
    assert diff < 1e-8 and math.remainder(theta + 0.1, math.pi / 5) == pytest.approx(0.0, abs=1e-6)
    # and the asymmetric beam lacks the petals' 2|l|-fold rotation symmetry
    x, y, _ = polar(radii, 720)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    assert np.max(np.abs(asymmetric.intensity(x, y) - asymmetric.intensity(c * x - s * y, s * x + c * y))) > 0.05


def test_a_cw_and_the_mirrored_ccw_transit_differ_only_for_the_asymmetric_beam(quiet_paper_scene, asymmetric):
    def bursts(beam):
        sim = Simulator(replace(quiet_paper_scene, beam=beam))
        ccw = sim.transit(ArcTrajectory(R=300, D=250, phi=0.5, omega=300), noise=False).power
        cw = sim.transit(ArcTrajectory(R=300, D=250, phi=-0.5, omega=-300), noise=False).power
        return ccw, cw

    ccw, cw = bursts(PetalBeam(l=4, w0=W0))
    assert ccw.size == cw.size and np.allclose(ccw, cw, rtol=1e-6, atol=1e-6 * ccw.max())
    ccw, cw = bursts(asymmetric)
    assert ccw.size == cw.size and np.max(np.abs(ccw - cw)) > 0.05 * ccw.max()


# --- random phase -------------------------------------------------------------------------------


def test_random_phase_is_deterministic_by_seed_and_differs_between_seeds(speckle):
    again = RandomPhaseBeam(seed=11)
    other = RandomPhaseBeam(seed=12)
    x, y = np.meshgrid(np.linspace(-400, 400, 401), np.linspace(-400, 400, 401))
    a, b, c = speckle.intensity(x, y), again.intensity(x, y), other.intensity(x, y)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(speckle.slm_phase(), again.slm_phase())
    assert again == speckle and again.cache_key() == speckle.cache_key() and hash(again) == hash(speckle)
    assert other != speckle and other.cache_key() != speckle.cache_key()
    lit = np.hypot(x, y) <= speckle.radius
    assert np.corrcoef(a[lit], c[lit])[0, 1] < 0.5
    assert not np.allclose(speckle.slm_phase(), other.slm_phase())


def test_random_phase_is_peak_normalised_with_its_lit_disc_and_field_stop(speckle):
    x, y = np.meshgrid(np.linspace(-480, 480, 961), np.linspace(-480, 480, 961))
    intensity = speckle.intensity(x, y)
    assert intensity.min() >= 0.0 and intensity.max() <= 1.0
    assert intensity.max() > 0.95  # the peak sample is 1; a 1 px grid passes close to it
    rho = np.hypot(x, y)
    assert np.all(intensity[rho > speckle.stop_radius] == 0.0)
    assert speckle.extent() == speckle.stop_radius == 3.0 * speckle.radius
    assert intensity[rho <= speckle.radius].sum() / intensity.sum() == pytest.approx(LIT_FRACTION, abs=0.01)
    assert speckle.lit_power() == pytest.approx(LIT_FRACTION * float(np.sum(speckle.input_amplitude() ** 2)), rel=2e-3)
    assert 0.0 < speckle.stopped_fraction < 0.02
    assert speckle.petal_radius == speckle.radius
    far = np.array([1e4, 1e9, 1e300])
    assert np.all(speckle.intensity(far, far) == 0.0)


def test_random_phase_has_the_documented_statistics():
    """θ = σ·n, n unit-variance with autocorrelation exp(−Δ²/ℓ_c²): checked on a screen of many
    correlation cells, averaged over seeds; the beam shows exactly that screen."""
    sigma, lc = 1.7, 4.0
    var, corr = [], []
    for seed in range(8):
        theta = random_phase_screen(seed, 400, lc, sigma)
        var.append(theta.var())
        lag = int(lc)
        corr.append(0.5 * (np.mean(theta[:, lag:] * theta[:, :-lag]) + np.mean(theta[lag:] * theta[:-lag])) / np.mean(theta * theta))
    assert math.sqrt(np.mean(var)) == pytest.approx(sigma, rel=0.03)
    assert np.mean(corr) == pytest.approx(math.exp(-1.0), abs=0.02)
    beam = RandomPhaseBeam(seed=4, correlation_length=20.0, phase_std=2.0)
    np.testing.assert_array_equal(beam.slm_phase(), random_phase_screen(4, beam.patch_size, 20.0, 2.0))
    other = random_phase_screen(5, 400, lc, sigma)
    assert abs(np.corrcoef(theta.ravel(), other.ravel())[0, 1]) < 0.05  # seeds are independent


def test_random_phase_refuses_a_speckle_too_broad_for_the_pixels():
    with pytest.raises(ParameterError, match="correlation_length"):
        RandomPhaseBeam(seed=1, correlation_length=2.0, phase_std=2 * math.pi)


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: SuperpositionBeam(w0=W0, modes=[]), "beam.modes must hold"),
        (lambda: SuperpositionBeam(w0=W0, modes={"l": 4}), "beam.modes must be a list"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "weight": 0.0}]), "at least one weight"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4}, {"l": 2.5}]), r"beam.modes\[1\].l must be an integer, got 2.5"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "p": -1}]), r"beam.modes\[0\].p must be in 0 … 20, got -1"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 41}]), r"\|l\| <= 40, got 41"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "weight": math.nan}]), r"beam.modes\[0\].weight must be finite"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "weight": -0.5}]), r"beam.modes\[0\].weight must be >= 0, got -0.5"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "phase": math.inf}]), r"beam.modes\[0\].phase must be finite"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4}, {"l": 4, "weight": 0.2}]), r"beam.modes\[1\] repeats mode \(l = 4, p = 0\)"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"l": 4, "q": 1}]), r"beam.modes\[0\] has unknown keys \['q'\]"),
        (lambda: SuperpositionBeam(w0=W0, modes=[{"p": 1}]), r"beam.modes\[0\].l is required"),
        (lambda: SuperpositionBeam(w0=0.0, modes=ASYMMETRIC), "beam.w0 must be > 0, got 0.0"),
        (lambda: SuperpositionBeam(w0=W0, modes=ASYMMETRIC, gaussians=0), "beam.gaussians must be >= 1, got 0"),
        (lambda: LGMode(l=True), "mode.l must be an integer, got True"),
        (lambda: RandomPhaseBeam(seed=-1), "beam.seed must be >= 0, got -1"),
        (lambda: RandomPhaseBeam(seed=1.5), "beam.seed must be an integer, got 1.5"),
        (lambda: RandomPhaseBeam(seed=1, radius=-3.0), "beam.radius must be > 0, got -3.0"),
        (lambda: RandomPhaseBeam(seed=1, correlation_length=0.5), "beam.correlation_length must be >= 1 SLM px, got 0.5"),
        (lambda: RandomPhaseBeam(seed=1, phase_std=0.0), "beam.phase_std must be > 0, got 0.0"),
        (lambda: RandomPhaseBeam(seed=1, aperture=500.0), "beam.aperture must be in 4 … 128 SLM px, got 500.0"),
        (lambda: RandomPhaseBeam(seed=1, input_waist=math.nan), "beam.input_waist must be finite"),
        (lambda: RandomPhaseBeam(seed=1, field_stop=1.0), r"beam.field_stop must be >= 1.5 \(× the lit radius\), got 1.0"),
        (lambda: RandomPhaseBeam(seed=1, gaussians=0), "beam.gaussians must be >= 1, got 0"),
    ],
)
def test_bad_probe_parameters_raise_parameter_errors_naming_the_value(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_random_phase_rejects_a_phase_of_another_shape(speckle):
    with pytest.raises(ParameterError, match="must be 129x129"):
        speckle.slm_field(np.zeros((10, 10)))
    with pytest.raises(ParameterError, match="non-finite"):
        speckle.slm_field(np.full((129, 129), np.nan))


# --- scenes -------------------------------------------------------------------------------------

SUPERPOSITION_TOML = """
name = "asymmetric"
[beam]
kind = "superposition"
w0 = 93.84
modes = [{ l = 4 }, { l = -4, weight = 0.6 }, { l = 1, p = 0, weight = 0.3, phase = 0.5 }]
[particle]
radius = 20.0
"""

RANDOM_TOML = """
name = "speckle"
[beam]
kind = "random_phase"
seed = 7
radius = 150.0
correlation_length = 28.0
[particle]
radius = 20.0
"""


@pytest.mark.parametrize("text", [SUPERPOSITION_TOML, RANDOM_TOML], ids=["superposition", "random_phase"])
def test_new_beam_scenes_parse_round_trip_and_hash_stably(tmp_path, text):
    scene = scene_from_dict(tomllib.loads(text))
    path = tmp_path / "scene.toml"
    path.write_text(scene_toml(scene.to_dict()))
    again = load_scene(path)
    assert again == scene
    assert again.content_hash() == scene.content_hash()
    assert again.to_dict() == scene.to_dict()
    assert scene.training.constrain_R  # the beam's r_p bounds the training orbits
    assert scene.fit_slots == scene.beam.gaussians
    side = 2 * math.ceil(scene.beam.extent() + 20.0) + 3
    assert (scene.grid.width, scene.grid.height) == (side, side)
    assert scene.content_hash() not in {PAPER_HASH, load_scene("paper-lab").content_hash()}


def test_a_changed_parameter_changes_the_scene_hash_and_old_scenes_keep_theirs():
    d = tomllib.loads(SUPERPOSITION_TOML)
    base = scene_from_dict(d).content_hash()
    d["beam"]["modes"][1]["weight"] = 0.61
    assert scene_from_dict(d).content_hash() != base
    r = tomllib.loads(RANDOM_TOML)
    base_r = scene_from_dict(r).content_hash()
    r["beam"]["seed"] = 8
    assert scene_from_dict(r).content_hash() != base_r
    assert load_scene("paper").content_hash() == PAPER_HASH


def test_superposition_scene_fit_slots_follow_the_largest_l():
    scene = scene_from_dict(tomllib.loads(SUPERPOSITION_TOML))
    assert scene.fit_slots == 8
    d = tomllib.loads(SUPERPOSITION_TOML)
    d["beam"]["gaussians"] = 5
    assert scene_from_dict(d).fit_slots == 5


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda b: b.update(modes=[{"l": 4, "q": 1}]), r"unknown key beam.modes\[0\].'q'"),
        (lambda b: b.update(modes=[{"weight": 1.0}]), r"beam.modes\[0\].l is required"),
        (lambda b: b.update(modes=[{"l": 4, "weight": "big"}]), r"beam.modes\[0\].weight must be a number"),
        (lambda b: b.update(modes=[{"l": 2.5}]), r"beam.modes\[0\].l must be an integer"),
        (lambda b: b.update(modes=[]), "beam.modes must be a non-empty array"),
        (lambda b: b.update(modes=[4, -4]), r"beam.modes\[0\] must be a table"),
        (lambda b: b.pop("modes"), "beam.modes is required"),
        (lambda b: b.update(seed=3), "unknown key beam.'seed' for beam.kind = 'superposition'"),
    ],
)
def test_bad_superposition_tables_name_the_key(change, match):
    d = tomllib.loads(SUPERPOSITION_TOML)
    change(d["beam"])
    with pytest.raises(SceneError, match=match):
        scene_from_dict(d)


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda b: b.pop("seed"), "beam.seed is required"),
        (lambda b: b.update(seed=-2), "beam.seed must be >= 0, got -2"),
        (lambda b: b.update(phase_std="pi"), "beam.phase_std must be a number"),
        (lambda b: b.update(modes=[]), "unknown key beam.'modes' for beam.kind = 'random_phase'"),
    ],
)
def test_bad_random_phase_tables_name_the_key(change, match):
    d = tomllib.loads(RANDOM_TOML)
    change(d["beam"])
    with pytest.raises(SceneError, match=match):
        scene_from_dict(d)


# --- simulation through the new beams -----------------------------------------------------------


@pytest.mark.parametrize("text", [SUPERPOSITION_TOML, RANDOM_TOML], ids=["superposition", "random_phase"])
def test_transits_and_the_field_bank_work_through_the_new_beams(text):
    scene = scene_from_dict(tomllib.loads(text)).with_detector(noise_std=0.0)
    sim = Simulator(scene)
    lit = ArcTrajectory(R=300, D=250, phi=0.5, omega=300)
    tr = sim.transit(lit, noise=False)
    assert not tr.empty and tr.peak > 0.05 * sim.field.peak and np.all(np.isfinite(tr.power))
    # a small orbit in a corner of the grid, wholly beyond the beam's extent, collects nothing
    half = scene.grid.half_width
    dark = ArcTrajectory(R=30.0, D=0.9 * math.sqrt(2.0) * half, phi=math.pi / 4, omega=300)
    assert 0.9 * math.sqrt(2.0) * half - 30.0 > scene.beam.extent() + scene.particle.radius
    assert sim.transit(dark, noise=False).empty
    # the field bank (drawn radius and waist) agrees with the cached field for the nominal beam
    bank = FieldBank(scene.beam, scene.particle.kernel, scene.grid, scene.particle.radius)
    x, y = np.array([0.0, 60.0, -120.0, 30.0]), np.array([0.0, 40.0, 90.0, -150.0])
    nominal = bank.sample(x, y, Conditions(particle_radius=20.0, noise_std=0.0, gain=1.0, offset=0.0))
    np.testing.assert_allclose(nominal, sim.field.sample(x, y), rtol=1e-4, atol=1e-6 * sim.field.peak)
    drawn = bank.sample(x, y, Conditions(particle_radius=22.5, noise_std=0.0, gain=1.0, offset=0.0, waist=1.03))
    assert np.all(np.isfinite(drawn)) and drawn.max() > 0.0 and not np.allclose(drawn, nominal)


# --- multiplexing -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pair_beams(asymmetric):
    return PetalBeam(l=4, w0=W0), asymmetric


def test_alternating_patterns_share_the_bursts_that_avoid_the_settle(pair_beams):
    pair = MultiplexedPair(*pair_beams, mode="alternate", dwell_s=1.0, settle_s=0.2)
    share = pair.burst_share(0.01)
    assert share.of == "bursts"
    assert share.first == share.second == pytest.approx((1.0 - 0.2 - 0.01) / 2)
    assert share.lost == pytest.approx(0.21)
    assert pair.sample_share().first == pytest.approx(0.4) and pair.duty_cycle == pytest.approx(0.8)
    assert pair.burst_share(0.9).first == 0.0 and pair.burst_share(0.9).lost == 1.0
    t = np.array([0.0, 0.19, 0.2, 0.99, 1.05, 1.25, 2.3])
    np.testing.assert_array_equal(pair.pattern_at(t), [-1, -1, 0, 0, -1, 1, 0])
    # the share is what uniformly placed bursts find: entirely inside one settled turn
    starts = np.random.default_rng(3).uniform(0.0, 20.0, 40000)
    ends = starts + 0.01
    a, b = pair.pattern_at(starts), pair.pattern_at(ends)
    same_turn = np.floor(starts / pair.period_s) == np.floor(ends / pair.period_s)
    first = np.mean((a == 0) & (b == 0) & same_turn)
    assert first == pytest.approx(share.first, abs=0.01)


def test_within_burst_patterns_share_the_samples_at_the_dmd_rate(pair_beams):
    pair = MultiplexedPair(*pair_beams, mode="within_burst", pattern_rate_hz=DMD_MAX_PATTERN_RATE_HZ)
    share = pair.sample_share(fs=100_000.0)
    assert (share.first, share.second, share.lost, share.of) == (0.5, 0.5, 0.0, "samples")
    assert pair.samples_per_turn(100_000.0) == pytest.approx(100_000.0 / 4225.0)
    assert pair.turns_per_burst(0.01) == pytest.approx(0.01 * 4225.0 / 2)
    assert pair.burst_share(0.01).first == 1.0
    k = np.arange(4000)
    idx = pair.pattern_at(k / 100_000.0)
    assert set(np.unique(idx)) == {0, 1} and abs(np.mean(idx == 0) - 0.5) < 0.01
    # with a black fill after each pattern the dark gap is lost
    video = MultiplexedPair(*pair_beams, mode="within_burst", pattern_rate_hz=DMD_VIDEO_PORT_PATTERN_RATE_HZ, dark_s=300e-6)
    s = video.sample_share(fs=100_000.0)
    assert s.lost == pytest.approx(300e-6 * 1440.0) and s.first == pytest.approx((1 - 300e-6 * 1440.0) / 2)
    assert np.mean(video.pattern_at(np.arange(100_000) / 100_000.0) == -1) == pytest.approx(s.lost, abs=0.01)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"mode": "sideways"}, "multiplex.mode must be one of"),
        ({"mode": "alternate", "settle_s": 1.5, "dwell_s": 1.0}, "settle_s = 1.5 s must be shorter than dwell_s = 1.0 s"),
        ({"mode": "alternate", "settle_s": -0.1}, "multiplex.settle_s must be >= 0, got -0.1"),
        ({"mode": "alternate", "dwell_s": math.inf}, "multiplex.dwell_s must be finite"),
        ({"mode": "within_burst", "pattern_rate_hz": 5000.0}, "pattern_rate_hz must be <= 4225 Hz.*got 5000.0"),
        ({"mode": "within_burst", "pattern_rate_hz": 0.0}, "pattern_rate_hz must be > 0, got 0.0"),
        ({"mode": "within_burst", "dark_s": 100e-6}, "dark_s must be 0 or >= 230 us"),
        ({"mode": "within_burst", "pattern_rate_hz": 4000.0, "dark_s": 230e-6}, "shorter than the DLPC350's 1-bit minimum 235 us"),
    ],
)
def test_bad_multiplex_settings_name_the_value(pair_beams, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        MultiplexedPair(*pair_beams, **kwargs)


def test_multiplex_refuses_one_beam_twice_and_too_slow_a_daq(pair_beams):
    with pytest.raises(ParameterError, match="the same beam"):
        MultiplexedPair(PetalBeam(l=4, w0=W0), PetalBeam(l=4, w0=W0))
    with pytest.raises(ParameterError, match="multiplex.second must be a Beam"):
        MultiplexedPair(PetalBeam(l=4, w0=W0), "ring")  # type: ignore[arg-type]
    pair = MultiplexedPair(*pair_beams, mode="within_burst")
    with pytest.raises(ParameterError, match="samples per 237 us exposure"):
        pair.sample_share(fs=2000.0)
    with pytest.raises(ParameterError, match="needs the sample rate"):
        pair.sample_share()
    with pytest.raises(ParameterError, match="shorter than one turn of both patterns"):
        pair.burst_share(1e-4)
    assert pair.describe()["pattern_rate_hz"] == 4225.0 and "settle_s" not in pair.describe()
    alt = MultiplexedPair(FringeBeam(fringe_spacing=20.0), pair_beams[0])
    assert alt.describe()["settle_s"] == 0.2 and alt.describe()["first"]["kind"] == "fringe"
