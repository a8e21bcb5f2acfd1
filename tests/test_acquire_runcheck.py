"""The run-level check: a run that does not look like the model's scene is warned about once."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from angvel.instrument.regress.runcheck import BurstSummary, ModelExpectation, RunCheck

EXPECT = ModelExpectation(model="m", noise_std=(1.0, 8.0), peak_snr=(20.0, 500.0),
                          duration=(2e-4, 1.5e-2), n_samples=(60, 2700))


def bursts(n, rng, sigma=2.0, snr=(30, 400), dur=(1e-3, 1e-2), unlike=0.0, uncertain=0.0):
    for _ in range(n):
        yield BurstSummary(
            noise_sigma=sigma * rng.uniform(0.9, 1.1), peak_snr=rng.uniform(*snr),
            duration=rng.uniform(*dur), n_samples=int(rng.integers(100, 2000)), unlike=rng.uniform() < unlike,
            uncertain=bool(uncertain) and rng.uniform() < uncertain,  # no draw at 0: the other streams stay
        )


def run(check, source):
    warnings = [w for w in (check.add(b) for b in source) if w]
    return warnings


def test_a_run_like_the_models_scene_gives_no_warning():
    check = RunCheck(EXPECT)
    assert run(check, bursts(2000, np.random.default_rng(0))) == []
    assert check.warning is None


def test_too_much_noise_is_warned_about_once_with_the_factor():
    check = RunCheck(EXPECT)
    warnings = run(check, bursts(1000, np.random.default_rng(1), sigma=24.8))
    assert len(warnings) == 1
    assert "noise σ" in warnings[0] and "3.1 × the top of the model's range" in warnings[0]
    assert "train a model for this scene" in warnings[0]


def test_too_little_noise_is_named_too():
    check = RunCheck(EXPECT)
    (w,) = run(check, bursts(100, np.random.default_rng(2), sigma=0.25))
    assert "below the model's range" in w


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"snr": (3, 15)}, "peak SNR outside"),
        ({"dur": (2e-2, 5e-2)}, "burst duration outside"),
        ({"unlike": 0.6}, "features unlike"),
    ],
)
def test_shapes_and_brightness_outside_the_training_ranges(kw, words):
    (w,) = run(RunCheck(EXPECT), bursts(300, np.random.default_rng(3), **kw))
    assert words in w


def test_a_few_odd_bursts_are_not_a_run_problem():
    rng = np.random.default_rng(4)
    mixed = list(bursts(900, rng)) + list(bursts(100, rng, snr=(3, 15)))
    rng.shuffle(mixed)
    assert run(RunCheck(EXPECT), mixed) == []


def test_no_verdict_before_enough_bursts():
    check = RunCheck(EXPECT, min_bursts=50)
    assert run(check, bursts(49, np.random.default_rng(5), sigma=50.0)) == []
    assert check.add(next(bursts(1, np.random.default_rng(6), sigma=50.0))) is not None


def test_the_window_is_bounded():
    check = RunCheck(EXPECT, window=100)
    run(check, bursts(5000, np.random.default_rng(7)))
    assert len(check._bursts) == 100


@pytest.mark.parametrize("name, noise", [("paper-ideal", (2.0, 2.0)), ("default", (1.0105, 7.9177))])
def test_expectation_from_the_bundled_cards(name, noise):
    """paper-ideal: the paper scene, one noise level; default: paper-lab's σ log-uniform over
    1–8, whose central 99 % is 1.0105–7.918."""
    card = json.loads((resources.files("angvel.models") / f"{name}.json").read_text())
    e = ModelExpectation.from_card(card)
    assert e.noise_std == pytest.approx(noise, rel=1e-4)
    assert e.peak_snr == tuple(card["feature_ranges"]["peak_snr"])
    assert e.model == card["name"] == name
    assert e.uncertain_rate == pytest.approx(1 - card["trust_quantile"])


@pytest.mark.parametrize("seed", range(20))
def test_the_models_own_rate_of_uncertain_estimates_gives_no_warning(seed):
    """1 − trust_quantile of a model's own bursts are above its trust limit: at that rate a run
    is not warned about, looking after every one of 2000 bursts (the bound is 6 standard
    deviations above the rate, so that repeated looks do not add up to a false alarm)."""
    from dataclasses import replace

    check = RunCheck(replace(EXPECT, uncertain_rate=0.1))
    assert run(check, bursts(2000, np.random.default_rng(seed), uncertain=0.1)) == []


@pytest.mark.parametrize("rate, n, warned", [(0.45, 60, True), (0.76, 60, True), (0.25, 1000, True), (0.13, 1000, False)])
def test_a_run_of_mostly_uncertain_estimates_is_warned_about(rate, n, warned):
    from dataclasses import replace

    check = RunCheck(replace(EXPECT, uncertain_rate=0.1))
    warnings = run(check, bursts(n, np.random.default_rng(3), uncertain=rate))
    assert bool(warnings) == warned
    if warned:
        assert "less certain than the model's trust limit (on its own scene 10 %)" in warnings[0]


def test_the_uncertain_rate_comes_from_the_cards_trust_quantile():
    card = {"name": "m", "trust_quantile": 0.9, "feature_ranges": {}}
    assert ModelExpectation.from_card(card).uncertain_rate == pytest.approx(0.1)
    assert ModelExpectation.from_card({"name": "m", "feature_ranges": {}}).uncertain_rate is None
