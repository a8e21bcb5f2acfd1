"""The envelope rule (which scenes a model accepts) and the feature-distance score."""

from __future__ import annotations

import json
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest
from scipy import stats

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.envelope import (
    FeatureDensity,
    card_envelope,
    check_scene_against_card,
    compare_envelopes,
    feature_density,
    scene_envelope,
)
from angvel.instrument.regress.errors import ModelMismatchError
from angvel.instrument.sim.beams import PetalBeam
from angvel.instrument.sim.particle import Particle
from angvel.instrument.sim.scene import load_scene


def _card(name: str) -> dict:
    return json.loads((resources.files("angvel.models") / f"{name}.json").read_text())


@pytest.fixture(scope="module")
def lab_envelope():
    return {"name": "paper-lab model", "envelope": scene_envelope(load_scene("paper-lab"))}


def test_the_paper_scene_is_inside_the_bundled_models_envelopes(paper_scene):
    for name in ("default", "paper-ideal", "paper-mlp"):
        assert check_scene_against_card(_card(name), paper_scene).inside


def test_an_older_card_gets_its_envelope_from_the_scene_it_records(paper_scene):
    card = _card("paper-ideal")
    assert "envelope" not in card
    assert card_envelope(card) == scene_envelope(paper_scene)


def test_a_lab_scene_is_outside_the_ideal_models_envelope_by_name(paper_scene):
    verdict = check_scene_against_card(_card("paper-ideal"), load_scene("paper-lab"))
    assert not verdict.inside and not verdict.fixed
    named = " ".join(verdict.outside)
    for key in ("particle_radius", "noise_std", "gain", "waist", "pedestal"):
        assert key in named


@pytest.mark.parametrize(
    "change, inside",
    [
        (lambda s: s, True),
        (lambda s: s.with_detector(noise_std=4.0), True),  # noise × 2
        (lambda s: s.with_detector(noise_std=6.0), True),  # noise × 3
        (lambda s: s.with_detector(noise_std=12.0), False),  # noise × 6: beyond
        (lambda s: replace(s, particle=Particle(18.0)), True),  # radius − 10 %
        (lambda s: replace(s, particle=Particle(22.0)), True),  # radius + 10 %
        (lambda s: replace(s, particle=Particle(14.0)), False),  # radius − 30 %: beyond
        (lambda s: replace(s, particle=Particle(26.0)), False),  # radius + 30 %: beyond
        (lambda s: replace(s, beam=replace(s.beam, w0=s.beam.w0 * 1.03)), True),  # waist + 3 %
        (lambda s: replace(s, beam=replace(s.beam, w0=s.beam.w0 * 0.97)), True),  # waist − 3 %
        (lambda s: s.with_detector(gain=0.5), True),
        (lambda s: s.with_detector(gain=2.0), True),
        (lambda s: replace(s, pixel_snap=True), True),  # a pixel-snapped DMD video
    ],
)
def test_the_standard_panel_lies_inside_the_lab_envelope_and_the_beyond_scenes_do_not(paper_scene, lab_envelope, change, inside):
    assert check_scene_against_card(lab_envelope, change(paper_scene)).inside is inside


def test_an_l3_beam_is_refused_naming_the_fixed_part(paper_scene, lab_envelope):
    l3 = replace(paper_scene, beam=PetalBeam(l=3, w0=93.84))
    with pytest.raises(ModelMismatchError, match="l is 3, the model's is 4"):
        check_scene_against_card(lab_envelope, l3)
    with pytest.raises(ModelMismatchError, match="fs is 200000.0"):
        check_scene_against_card(_card("default"), paper_scene.with_fs(200_000.0))


def test_compare_envelopes_reports_each_range_outside():
    model = {"fixed": {"fs": 1.0}, "ranges": {"a": [0.0, 1.0], "b": [2.0, 3.0]}}
    scene = {"fixed": {"fs": 1.0}, "ranges": {"a": [0.5, 1.5], "b": [2.0, 3.0], "c": [9.0, 9.0]}}
    v = compare_envelopes(model, scene)
    assert v.fixed == () and len(v.outside) == 1 and v.outside[0].startswith("a [0.5, 1.5]")


# --- feature distance -----------------------------------------------------------------------

def test_feature_density_threshold_is_the_validation_quantile_of_chi2():
    rng = np.random.default_rng(0)
    cov = np.array([[2.0, 0.9, 0.0], [0.9, 1.0, 0.3], [0.0, 0.3, 0.5]])
    draw = lambda n: rng.multivariate_normal([1.0, -2.0, 5.0], cov, size=n)  # noqa: E731
    dens = feature_density(draw(50_000), draw(50_000), quantile=0.99)
    # for Gaussian features d² follows χ² with F degrees of freedom
    assert dens.threshold == pytest.approx(stats.chi2.ppf(0.99, 3), rel=0.03)
    fresh = dens.distance2(draw(20_000))
    assert np.mean(fresh > dens.threshold) == pytest.approx(0.01, abs=0.003)
    # a shifted population (another noise level, particle, beam) is mostly beyond it
    shifted = dens.distance2(draw(5000) + np.array([0.0, 3.0, 0.0]))
    assert np.mean(shifted > dens.threshold) > 0.9


def test_feature_density_round_trips_through_the_card():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 4))
    dens = feature_density(x, rng.normal(size=(100, 4)))
    back = FeatureDensity.from_card(json.loads(json.dumps(dens.to_card())))
    assert np.allclose(back.distance2(x[:10]), dens.distance2(x[:10]), rtol=1e-12)


def test_feature_density_survives_a_constant_feature():
    rng = np.random.default_rng(2)
    x = np.column_stack([rng.normal(size=300), np.full(300, 3.0)])
    dens = feature_density(x, x[:50])
    assert np.all(np.isfinite(dens.distance2(x)))


def test_feature_density_bad_input():
    with pytest.raises(ParameterError, match="F \\+ 2"):
        feature_density(np.zeros((3, 4)), np.zeros((3, 4)))
    with pytest.raises(ParameterError, match="validation"):
        feature_density(np.random.default_rng(0).normal(size=(50, 2)), np.zeros((0, 2)))
    with pytest.raises(ParameterError, match="quantile"):
        feature_density(np.random.default_rng(0).normal(size=(50, 2)), np.ones((5, 2)), quantile=1.0)
    with pytest.raises(ParameterError, match="malformed"):
        FeatureDensity.from_card({"mean": [0.0]})
    dens = feature_density(np.random.default_rng(0).normal(size=(50, 2)), np.ones((5, 2)))
    with pytest.raises(ParameterError, match="2 columns"):
        dens.distance2(np.zeros((1, 3)))


def test_the_live_predictor_flags_every_estimate_of_a_scene_outside_the_envelope(paper_scene):
    from angvel.instrument.acquire.model import load_predictor
    from angvel.instrument.acquire.results import flag_names

    pred = load_predictor("paper-ideal")
    n = pred.model.n_features
    x = np.abs(np.random.default_rng(0).normal(size=(3, n)))  # any rows: the scene flag does not look at them
    lab = load_scene("paper-lab")
    verdict = pred.check_scene(lab.content_hash(), lab.name, lab)
    assert verdict is not None and not verdict.inside
    flags = pred.predict(x)["flags"]
    assert all("scene outside the model's envelope" in flag_names(int(f)) for f in flags)
    # back on its own scene: the envelope flag is gone
    assert pred.check_scene(paper_scene.content_hash(), "paper", paper_scene).inside
    assert not any("scene outside the model's envelope" in flag_names(int(f)) for f in pred.predict(x)["flags"])


@pytest.mark.parametrize("name", ["default", "paper-ideal"])
def test_the_bundled_cards_flag_features_unlike_their_training_set(name):
    from angvel.instrument.regress.runtime import FLAG_UNLIKE, resolve_model

    model = resolve_model(name)
    assert model.density is not None and model.density.quantile == pytest.approx(0.995)
    # the density lives in the network's input transform: build a raw feature vector whose
    # transformed value lies 20 training spreads from the training mean in every input
    t = model._density_transform
    assert t is not None
    z = model.density.mean + 20.0
    y = z * t.std + t.mean
    far = np.where(t.log_mask, np.exp(y) - t.eps, y)
    (est,) = model.estimate([far[None, :]])
    assert FLAG_UNLIKE in est.flags


def test_the_default_models_envelope_is_the_paper_lab_scenes(paper_scene):
    """The bundled default is trained on paper-lab: its card records that scene's envelope, which
    holds the standard panel and the paper scene, and refuses another beam by its fixed part."""
    card = _card("default")
    assert card["scene"]["name"] == "paper-lab"
    assert card_envelope(card) == scene_envelope(load_scene("paper-lab"))
    for change, inside in [(lambda s: s, True), (lambda s: s.with_detector(noise_std=6.0), True),
                           (lambda s: s.with_detector(noise_std=12.0), False),
                           (lambda s: replace(s, particle=Particle(14.0)), False)]:
        assert check_scene_against_card(card, change(paper_scene)).inside is inside
