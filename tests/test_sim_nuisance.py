"""Scenes that say what varies: nuisance distributions, their envelopes, the field bank and
streams that draw from them (issue: "Ω that holds up off the ideal bench")."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from angvel.instrument.errors import SceneError
from angvel.instrument.sim.beams import PetalBeam
from angvel.instrument.sim.field import build_field
from angvel.instrument.sim.fieldbank import FieldBank
from angvel.instrument.sim.nuisance import (
    Conditions,
    Drift,
    LogNormal,
    LogUniform,
    Normal,
    Uniform,
    parse_distribution,
)
from angvel.instrument.sim.scene import load_scene, scene_from_dict
from angvel.instrument.sim.stream import FlowStream, _OrnsteinUhlenbeck, read_truth_csv, write_truth_csv


def _nominal(**kw) -> Conditions:
    base = dict(particle_radius=20.0, noise_std=2.0, gain=1.0, offset=0.0)
    return Conditions(**{**base, **kw})


# --- the paper scene is untouched ------------------------------------------------------------

def test_paper_scene_hash_is_the_one_the_bundled_models_were_trained_on(paper_scene):
    for name in ("paper-ideal", "paper-mlp"):
        card = json.loads((resources.files("angvel.models") / f"{name}.json").read_text())
        assert card["scene"]["name"] == "paper"
        assert paper_scene.content_hash() == card["scene"]["hash"]
    assert paper_scene.nuisance.is_empty
    assert "nuisance" not in paper_scene.to_dict()


def test_a_nuisance_table_enters_the_hash(paper_scene):
    d = paper_scene.to_dict()
    d["nuisance"] = {"noise_std": {"dist": "uniform", "low": 1.0, "high": 3.0}}
    other = scene_from_dict(d)
    assert other.content_hash() != paper_scene.content_hash()
    d["nuisance"] = {"noise_std": {"dist": "uniform", "low": 1.0, "high": 3.5}}
    assert scene_from_dict(d).content_hash() != other.content_hash()
    # round trip: the table a scene writes makes the same scene
    assert scene_from_dict(other.to_dict()).content_hash() == other.content_hash()


def test_paper_stream_draws_nothing_more(paper_scene):
    """Without nuisances every transit carries the scene's own values and the stream is the
    one the four original child generators make."""
    st = FlowStream(paper_scene, np.random.default_rng(5), n_transits=5)
    sig = st.read_to_end()
    assert {t.particle_radius for t in st.truth} == {20.0}
    assert {t.noise_std for t in st.truth} == {2.0}
    assert st._bank is None
    again = FlowStream(paper_scene, np.random.default_rng(5), n_transits=5).read_to_end()
    assert np.array_equal(sig, again)


# --- distributions and envelopes ------------------------------------------------------------

@pytest.mark.parametrize(
    "dist",
    [Uniform(1.0, 3.0), LogUniform(0.4, 2.5), LogNormal(20.0, 0.05), LogNormal(20.0, 0.3), Normal(0.0, 0.1)],
)
def test_envelope_holds_the_central_99_percent(dist):
    x = dist.sample(np.random.default_rng(11), 200_000)
    lo, hi = dist.envelope()
    inside = np.mean((x >= lo) & (x <= hi))
    assert abs(inside - 0.99) < 0.002
    assert abs(np.mean(x < lo) - 0.005) < 0.001  # central: equal tails


def test_lognormal_cv_is_the_coefficient_of_variation():
    x = LogNormal(20.0, 0.2).sample(np.random.default_rng(3), 400_000)
    assert abs(np.std(x) / np.mean(x) - 0.2) < 0.002
    assert abs(np.median(x) - 20.0) < 0.05


def test_paper_lab_envelope_contains_the_standard_panel_and_excludes_the_beyond_scenes():
    env = load_scene("paper-lab").nuisance.envelope()

    def inside(key, value):
        lo, hi = env[key]
        return lo <= value <= hi

    # standard panel: noise ×2, ×3; radius ±10 %; waist ±3 %; gain ×0.5, ×2; imbalance; pedestal
    for key, value in [("noise_std", 4.0), ("noise_std", 6.0), ("noise_std", 2.0),
                       ("particle_radius", 18.0), ("particle_radius", 22.0),
                       ("waist", 0.97), ("waist", 1.03), ("gain", 0.5), ("gain", 2.0),
                       ("imbalance", 0.92), ("imbalance", 1.08), ("pedestal", 0.03)]:
        assert inside(key, value), (key, value, env[key])
    # beyond: noise ×6, radius ±30 %
    for key, value in [("noise_std", 12.0), ("particle_radius", 14.0), ("particle_radius", 26.0)]:
        assert not inside(key, value), (key, value, env[key])


@pytest.mark.parametrize(
    "table, match",
    [
        ({"radius": 3}, "unknown key nuisance.radius"),
        ({"noise_std": {"dist": "gamma", "k": 2}}, "nuisance.noise_std.dist"),
        ({"noise_std": {"dist": "uniform", "low": 3.0, "high": 1.0}}, "low must be <= high"),
        ({"noise_std": {"dist": "uniform", "low": 1.0}}, "nuisance.noise_std.high is required"),
        ({"noise_std": {"dist": "uniform", "low": 1.0, "high": 2.0, "mode": 1}}, "unknown key nuisance.noise_std.mode"),
        ({"particle_radius": {"dist": "lognormal", "median": 0.0, "cv": 0.1}}, "median must be > 0"),
        ({"particle_radius": {"dist": "lognormal", "median": 20.0, "cv": -0.1}}, "cv must be >= 0"),
        ({"particle_radius": {"dist": "normal", "mean": 20.0, "std": 1.0}}, "physical range"),
        ({"gain": {"dist": "uniform", "low": 0.0, "high": 2.0}}, "nuisance.gain"),
        ({"ellipticity": {"dist": "uniform", "low": 0.9, "high": 1.1}}, "nuisance.ellipticity"),
        ({"pedestal": {"dist": "uniform", "low": 0.0, "high": 1.0}}, "nuisance.pedestal"),
        ({"pixel_snap": 1.5}, "nuisance.pixel_snap"),
        ({"noise_std": float("nan")}, "finite"),
        ({"noise_std": True}, "finite"),
        ({"gain_drift": {"rms": 0.01}}, "nuisance.gain_drift"),
        ({"gain_drift": {"rms": 0.01, "time_s": 0.0}}, "time_s must be > 0"),
        ({"offset_drift": {"rms": -1.0, "time_s": 1.0}}, "rms must be >= 0"),
    ],
)
def test_bad_nuisance_tables_name_the_key(paper_scene, table, match):
    d = paper_scene.to_dict()
    d["nuisance"] = table
    with pytest.raises(SceneError, match=match):
        scene_from_dict(d)


def test_petal_imperfections_need_a_petal_beam(paper_scene):
    d = paper_scene.to_dict()
    d["beam"] = {"kind": "ring", "l": 4, "w0": 93.84}
    d["training"]["constrain_R"] = True
    d["nuisance"] = {"imbalance": {"dist": "uniform", "low": 0.9, "high": 1.1}}
    with pytest.raises(SceneError, match="needs a petal beam"):
        scene_from_dict(d)


def test_a_bare_number_is_a_fixed_value():
    assert parse_distribution(3.5, "x").envelope() == (3.5, 3.5)
    assert parse_distribution(3.5, "x").is_fixed


# --- the field bank -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bank(paper_scene):
    return FieldBank(paper_scene.beam, paper_scene.particle.kernel, paper_scene.grid, 20.0)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(2)
    return rng.uniform(-420, 420, 4000), rng.uniform(-280, 280, 4000)


def test_bank_at_nominal_conditions_is_the_scene_field(paper_scene, bank, points):
    x, y = points
    ref = build_field(paper_scene.beam, paper_scene.particle, paper_scene.grid).sample(x, y)
    assert np.max(np.abs(bank.sample(x, y, _nominal()) - ref)) <= 1e-10 * ref.max()


@pytest.mark.parametrize("radius", [13.1, 17.3, 22.9, 27.7])
def test_bank_interpolates_the_radius(paper_scene, bank, points, radius):
    x, y = points
    from angvel.instrument.sim.particle import Particle

    ref = build_field(paper_scene.beam, Particle(radius, "area"), paper_scene.grid).sample(x, y)
    got = bank.sample(x, y, _nominal(particle_radius=radius))
    assert np.max(np.abs(got - ref)) < 1e-4 * ref.max()


@pytest.mark.parametrize("waist", [0.9, 0.96, 1.04, 1.1])
def test_bank_waist_scaling_matches_a_rebuilt_beam(paper_scene, bank, points, waist):
    x, y = points
    beam = replace(paper_scene.beam, w0=paper_scene.beam.w0 * waist)
    ref = build_field(beam, paper_scene.particle, paper_scene.grid).sample(x, y)
    got = bank.sample(x, y, _nominal(waist=waist))
    # both are bilinear samples of fields on the same pixel grid, at scaled points
    assert np.max(np.abs(got - ref)) < 1e-3 * ref.max()


def test_bank_imbalance_and_phase_error_match_the_beam_they_describe(paper_scene, bank, points):
    x, y = points
    # a phase error δ is a rotated pattern: the ideal beam with phase α + δ
    rotated = replace(paper_scene.beam, phase=0.3)
    ref = build_field(rotated, paper_scene.particle, paper_scene.grid).sample(x, y)
    assert np.max(np.abs(bank.sample(x, y, _nominal(phase_error=0.3)) - ref)) < 1e-9 * ref.max()
    # imbalance: the petal contrast drops to V = 2a/(1 + a²), power is kept
    g = paper_scene.grid
    xs, ys = g.pixel_centres()
    X, Y = np.meshgrid(xs, ys)
    a = 0.8
    lit = bank.sample(X.ravel(), Y.ravel(), _nominal(imbalance=a))
    ideal = bank.sample(X.ravel(), Y.ravel(), _nominal())
    assert abs(lit.sum() / ideal.sum() - 1) < 1e-6  # (the grid's rim cuts a little of either)
    assert lit.max() / ideal.max() == pytest.approx((1 + 2 * a / (1 + a * a)) / 2, rel=0.01)


def test_bank_ellipticity_keeps_power_and_stretches_the_pattern(paper_scene, bank):
    g = paper_scene.grid
    xs, ys = g.pixel_centres()
    X, Y = np.meshgrid(xs, ys)
    ideal = bank.sample(X.ravel(), Y.ravel(), _nominal())
    q = 1.1
    ell = bank.sample(X.ravel(), Y.ravel(), _nominal(ellipticity=q, ellipticity_angle=0.0))
    assert abs(ell.sum() / ideal.sum() - 1) < 1e-3
    # the second moment along x grows by q and along y shrinks by 1/q
    mx = lambda f: np.sum(f * X.ravel() ** 2) / f.sum()  # noqa: E731
    my = lambda f: np.sum(f * Y.ravel() ** 2) / f.sum()  # noqa: E731
    assert mx(ell) / mx(ideal) > 1.05 and my(ell) / my(ideal) < 0.95


def test_bank_pedestal_adds_a_background_of_the_disc_area(bank):
    far = bank.sample(np.array([0.0]), np.array([0.0]), _nominal(pedestal=0.05))
    base = bank.sample(np.array([0.0]), np.array([0.0]), _nominal())
    assert far[0] - base[0] == pytest.approx(0.05 * math.pi * 400.0)


def test_bank_pixel_snap_samples_pixel_centres(paper_scene, bank):
    x = np.array([10.3, -55.6, 120.49])
    y = np.array([3.2, 40.7, -80.51])
    snapped = bank.sample(x, y, _nominal(pixel_snap=True))
    field = build_field(paper_scene.beam, paper_scene.particle, paper_scene.grid)
    assert np.allclose(snapped, field.sample(x, y, snap=True), rtol=1e-10, atol=1e-9)


def test_bank_refuses_impossible_conditions(bank):
    x = y = np.zeros(1)
    from angvel.instrument.errors import ParameterError

    with pytest.raises(ParameterError, match="ellipticity"):
        bank.sample(x, y, _nominal(ellipticity=0.9))
    with pytest.raises(ParameterError, match="> 0"):
        bank.sample(x, y, _nominal(particle_radius=0.0))


# --- streams --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lab_scene():
    return load_scene("paper-lab")


@pytest.mark.parametrize("per_transit", [False, True])
def test_nuisance_streams_do_not_depend_on_block_sizes(lab_scene, per_transit):
    a = FlowStream(lab_scene, np.random.default_rng(7), n_transits=8, per_transit_runs=per_transit)
    whole = a.read_to_end()
    b = FlowStream(lab_scene, np.random.default_rng(7), n_transits=8, per_transit_runs=per_transit)
    parts = []
    rng = np.random.default_rng(0)
    while not b.finished:
        parts.append(b.read(int(rng.integers(1, 20_000))))
    assert np.array_equal(whole, np.concatenate(parts)[: whole.size])
    assert a.truth == b.truth


def test_a_run_shares_its_conditions_and_transits_draw_their_radius(lab_scene):
    st = FlowStream(lab_scene, np.random.default_rng(8), n_transits=40)
    st.read_to_end()
    assert len({(t.noise_std, t.gain, t.offset, t.waist, t.imbalance) for t in st.truth}) == 1
    radii = np.array([t.particle_radius for t in st.truth])
    assert len(set(radii)) == 40
    lo, hi = lab_scene.nuisance.envelope()["particle_radius"]
    assert np.mean((radii > lo) & (radii < hi)) > 0.9
    # the run's detector: its σ is the drawn one
    assert st._det.noise_std == st.truth[0].noise_std


def test_training_streams_draw_every_transit_anew(lab_scene):
    st = FlowStream(lab_scene, np.random.default_rng(9), n_transits=30, per_transit_runs=True)
    st.read_to_end()
    assert len({t.noise_std for t in st.truth}) == 30
    assert len({t.gain for t in st.truth}) == 30
    assert len({t.offset for t in st.truth}) == 1  # one DC level per stream
    lo, hi = lab_scene.nuisance.noise_std.envelope()
    assert all(0.99 * lo <= t.noise_std <= 1.01 * hi for t in st.truth)


def test_per_transit_noise_is_the_drawn_sigma(lab_scene):
    """The noise on the samples of each transit has the σ recorded in its truth row."""
    quiet = replace(lab_scene, nuisance=replace(lab_scene.nuisance, gain_drift=None, offset_drift=None))
    st = FlowStream(quiet, np.random.default_rng(12), n_transits=12, per_transit_runs=True)
    sig = st.read_to_end()
    checked = 0
    for prev, t in zip(st.truth, st.truth[1:]):
        # the gap before a transit carries its σ (the level switches at the previous stop)
        if t.start - prev.stop > 450:
            gap = sig[t.start - 400 : t.start]
            assert np.std(gap) == pytest.approx(t.noise_std, rel=0.2)
            checked += 1
    assert checked >= 8


def test_truth_rows_round_trip_their_conditions(tmp_path, lab_scene):
    st = FlowStream(lab_scene, np.random.default_rng(4), n_transits=3)
    st.read_to_end()
    path = tmp_path / "t.csv"
    write_truth_csv(st.truth, path)
    back = read_truth_csv(path)
    assert back == st.truth


def test_old_truth_tables_read_with_conditions_unknown(tmp_path):
    path = tmp_path / "old.csv"
    path.write_text("index,start,stop,omega,R,D,phi,direction,peak,full_orbit\n0,10,20,100.0,400.0,500.0,0.5,ccw,3.0,False\n")
    (row,) = read_truth_csv(path)
    assert row.particle_radius is None and row.noise_std is None and row.omega == 100.0


def test_ornstein_uhlenbeck_drift_has_its_rms_and_correlation_time():
    fs, tau = 1000.0, 0.05
    ou = _OrnsteinUhlenbeck(Drift(rms=0.02, time_s=tau), fs, np.random.default_rng(1))
    x = np.concatenate([ou.read(n) for n in (1, 999, 50_000, 149_000)])
    assert np.std(x) == pytest.approx(0.02, rel=0.05)
    lag = int(tau * fs)
    r = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1), abs=0.05)


def test_a_fully_snapped_run_samples_pixel_centres(paper_scene):
    d = paper_scene.to_dict()
    d["nuisance"] = {"pixel_snap": 1.0}
    snapped = scene_from_dict(d)
    st = FlowStream(snapped.with_detector(noise_std=0.0), np.random.default_rng(3), n_transits=2)
    st.read_to_end()
    assert all(t.pixel_snap for t in st.truth)


def test_petal_beam_fixture_is_a_petal(paper_scene):
    assert isinstance(paper_scene.beam, PetalBeam)
