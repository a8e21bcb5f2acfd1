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
    # the run check's ranges: the training set's support where the card has it
    assert e.peak_snr == tuple(card.get("feature_support", card["feature_ranges"])["peak_snr"])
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


def test_the_table_of_uncertain_rates_by_peak_snr_on_known_numbers():
    from angvel.instrument.errors import ParameterError
    from angvel.instrument.regress.runcheck import uncertain_rate_table

    snr = np.exp(np.linspace(np.log(20.0), np.log(2000.0), 1000))
    uncertain = snr < 100.0  # the dimmest bursts are the uncertain ones
    t = uncertain_rate_table(snr, uncertain, 4)
    assert t["n"] == [250, 250, 250, 250] and len(t["inner_edges"]) == 3
    assert t["inner_edges"][1] == pytest.approx(np.log(200.0), rel=1e-3)  # ln SNR halfway, log-spaced
    k0 = int(uncertain[:250].sum())
    assert t["rate"][0] == pytest.approx((k0 + 0.5) / 251)
    assert t["rate"][2] == t["rate"][3] == pytest.approx(0.5 / 251)  # none counted: small, not 0
    with pytest.raises(ParameterError, match="too few"):
        uncertain_rate_table(snr[:39], uncertain[:39], 4)
    with pytest.raises(ParameterError, match="one length"):
        uncertain_rate_table(snr, uncertain[:-1])
    bad = snr.copy()
    bad[5] = -1.0
    with pytest.raises(ParameterError, match="positive and finite"):
        uncertain_rate_table(bad, uncertain)


def _by_snr_expectation():
    """A model whose estimates are uncertain 40 % of the time below peak SNR 50 and 4 % above
    (10 % over its validation bursts, which are mostly brighter)."""
    from dataclasses import replace

    return replace(EXPECT, uncertain_rate=0.1, uncertain_by_snr=((np.log(50.0),), (0.4, 0.04)))


@pytest.mark.parametrize("seed", range(10))
def test_a_dim_run_with_the_uncertain_rate_its_brightness_gives_is_not_warned_about(seed):
    """A run inside the envelope but dim (peak SNR 20–45): 40 % of its estimates are uncertain,
    four times the card's overall 10 % — what its own scene gives at that brightness, so no
    warning; with the overall rate alone the same run was warned about."""
    from dataclasses import replace

    e = _by_snr_expectation()
    assert run(RunCheck(e), bursts(2000, np.random.default_rng(seed), snr=(20, 45), uncertain=0.4)) == []
    assert run(RunCheck(replace(e, uncertain_by_snr=None)),
               bursts(2000, np.random.default_rng(seed), snr=(20, 45), uncertain=0.4)) != []


def test_a_bright_run_with_many_uncertain_estimates_is_still_warned_about():
    (w,) = run(RunCheck(_by_snr_expectation()), bursts(1000, np.random.default_rng(11), snr=(60, 400), uncertain=0.2))
    assert "less certain than the model's trust limit (at this run's peak SNR its own scene gives 4 %)" in w


def test_the_card_gives_the_table_and_the_support_and_a_stated_flow_its_own_rate():
    card = {"name": "m", "trust_quantile": 0.9,
            "feature_ranges": {"peak_snr": [24.0, 1260.0], "duration_10_90": [1e-4, 1e-2]},
            "feature_support": {"peak_snr": [9.0, 4800.0]},
            "uncertain_by_snr": {"inner_edges": [3.0, 5.0], "rate": [0.5, 0.1, 0.02], "n": [10, 10, 10]}}
    e = ModelExpectation.from_card(card)
    assert e.peak_snr == (9.0, 4800.0) and e.duration == (1e-4, 1e-2)  # support where given
    assert [e.expected_uncertain(v) for v in (np.exp(2.0), np.exp(4.0), np.exp(6.0), 0.0)] == [0.5, 0.1, 0.02, 0.5]
    flow = e.for_flow(0.36, 2000, "solid-body")
    assert flow.uncertain_by_snr is None and flow.expected_uncertain(100.0) is None
    assert flow.uncertain_rate == 0.36


def test_the_window_forgets_the_expected_rates_of_the_bursts_it_drops():
    check = RunCheck(_by_snr_expectation(), window=100)
    run(check, bursts(300, np.random.default_rng(12), snr=(20, 45)))  # p = 0.4 each
    run(check, bursts(100, np.random.default_rng(13), snr=(60, 400)))  # then p = 0.04 each
    assert len(check._expected) == 100
    assert check._p_sum == pytest.approx(100 * 0.04) and check._pq_sum == pytest.approx(100 * 0.04 * 0.96)
