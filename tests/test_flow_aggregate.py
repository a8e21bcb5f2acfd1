"""The flow's Ω from many estimates (instrument/regress/aggregate.py), against synthetic truth:
the interval's coverage with a calibrated response, the weighted mean's bias, the χ² check
and the estimates a precision needs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.aggregate import CHI2_P_WARN, FlowAggregate, ResponseCalibration
from angvel.instrument.regress.runtime import bundled_model_path


def card_with_response(gain: float, rel_std: float = 0.1, count: int = 120, spread: tuple = ()) -> dict:
    """A card whose held-out bins say E[Ω̂ | Ω] = gain · Ω (25 bins of 39.5 rad/s from 50)."""
    bins = []
    for k in range(25):
        lo = 50.0 + 39.5 * k
        c = lo + 19.75
        bins.append({"lo": lo, "hi": lo + 39.5, "centre": c, "count": count, "mean": gain * c, "std": rel_std * c})
    card = {"metrics": {"trusted": {"bins": bins}, "limit_of_linearity_rad_s": None, "heldout": {"n_bursts": 3000}}}
    if spread:
        card["panels"] = {"standard": [{"inside_envelope": True, "unflagged": {"bias": b}} for b in spread]}
    return card


def feed(values, sigmas=None) -> FlowAggregate:
    agg = FlowAggregate()
    for k, v in enumerate(values):
        agg.add(v, None if sigmas is None else sigmas[k])
    return agg


def test_plain_mean_and_student_t_interval_without_calibration():
    x = np.random.default_rng(0).normal(400.0, 40.0, 50)
    r = feed(x).result(None, "no card")
    assert r.n == 50 and r.mean == pytest.approx(x.mean()) and r.std == pytest.approx(x.std(ddof=1))
    half = stats.t.ppf(0.975, 49) * x.std(ddof=1) / math.sqrt(50)
    assert (r.low, r.high) == pytest.approx((x.mean() - half, x.mean() + half))
    assert not r.calibrated and r.calibration_note == "no card" and r.systematic_rel is None


def test_the_calibrated_interval_holds_the_truth_95_percent_of_the_time():
    """A model reading 6 % high with 10 % scatter: the calibrated interval holds the true Ω in
    ~95 % of 400 runs of 60 estimates, the uncalibrated Student-t interval hardly ever."""
    cal = ResponseCalibration.from_card(card_with_response(1.06))
    rng = np.random.default_rng(42)
    held = raw = 0
    for _ in range(400):
        x = rng.normal(1.06 * 400.0, 0.1 * 1.06 * 400.0, 60)
        r = feed(x).result(cal)
        held += r.low <= 400.0 <= r.high
        raw += r.t_low <= 400.0 <= r.t_high
    assert 0.92 <= held / 400 <= 0.985
    assert raw / 400 < 0.2


def test_the_systematic_part_comes_from_the_panel_spread():
    cal = ResponseCalibration.from_card(card_with_response(1.0, spread=(0.02, 0.03, 0.05)))
    om, slope, u = cal.invert(400.0)
    assert om == pytest.approx(400.0, rel=1e-9) and slope == pytest.approx(1.0, rel=1e-6)
    assert u == pytest.approx(0.015, rel=0.05)  # half the range, with a small curve part
    r = feed(np.full(4, 400.0) + np.array([-1.0, 1.0, -1.0, 1.0])).result(cal)
    assert r.half_width_rel >= 1.96 * 0.015
    assert not r.reachable(0.01) and r.reachable(0.1)


def test_no_usable_bins_means_no_calibration():
    card = card_with_response(1.0, count=5)
    assert ResponseCalibration.from_card(card) is None
    assert ResponseCalibration.from_card({}) is None


def test_a_mean_outside_the_calibrated_range_is_not_corrected():
    cal = ResponseCalibration.from_card(card_with_response(1.0))
    r = feed([5.0, 6.0, 7.0]).result(cal)
    assert not r.calibrated and "outside the model's calibrated response" in r.calibration_note
    assert r.omega == pytest.approx(6.0) and r.low is not None


def test_weighted_mean_lies_low_when_sigma_grows_with_the_estimate():
    rng = np.random.default_rng(1)
    x = rng.normal(400.0, 40.0, 4000)
    r = feed(x, 0.1 * x).result(None)
    assert r.weighted_mean < r.mean - 0.5 * 0.01 * 400.0
    # about (σ/Ω)² × Ω̄ below it
    assert r.mean - r.weighted_mean == pytest.approx(3 * 0.01 * 400.0, rel=0.35)


def test_chi2_consistent_for_one_omega_and_not_for_a_turbulent_flow():
    rng = np.random.default_rng(7)
    sd = np.full(500, 40.0)
    steady = feed(rng.normal(400.0, 40.0, 500), sd).result(None)
    assert steady.consistent and steady.chi2 / steady.dof == pytest.approx(1.0, abs=0.15)
    turbulent = feed(rng.normal(400.0, 40.0, 500) * rng.lognormal(0.0, 0.1, 500), sd).result(None)
    assert turbulent.chi2_p < CHI2_P_WARN and turbulent.consistent is False


def test_estimates_needed_for_a_precision():
    x = np.random.default_rng(3).normal(400.0, 40.0, 200)
    r = feed(x).result(None)
    need = r.n_for_precision(0.01)
    assert need == math.ceil((1.959964 * x.std(ddof=1) / (0.01 * x.mean())) ** 2)
    with pytest.raises(ParameterError, match="precision"):
        r.n_for_precision(0.0)


@pytest.mark.parametrize("values", [[], [400.0]])
def test_few_estimates(values):
    r = feed(values).result(None)
    if not values:
        assert r is None
        return
    assert r.n == 1 and r.low is None and r.chi2 is None and r.n_for_precision(0.01) is None
    assert json.dumps(r.to_json(), allow_nan=False)


def test_non_finite_estimates_are_counted_not_averaged():
    agg = feed([400.0, math.nan, math.inf, 410.0], [40.0, 40.0, 40.0, math.nan])
    r = agg.result(None)
    assert agg.skipped == 2 and r.n == 2 and r.weighted_mean == pytest.approx(400.0)
    assert json.dumps(r.to_json(), allow_nan=False)


@pytest.mark.parametrize("name", ["default", "paper-ideal", "paper-mlp", "solid-body"])
def test_every_bundled_card_calibrates(name):
    card = json.loads(bundled_model_path(name).with_suffix(".json").read_text())
    cal = ResponseCalibration.from_card(card)
    assert cal is not None
    om, _, u = cal.invert(cal.expected(400.0))
    assert om == pytest.approx(400.0, rel=1e-6) and 0 < u < 0.1


def test_extend_is_add_for_each():
    rng = np.random.default_rng(5)
    x, sd = rng.normal(400.0, 40.0, 300), rng.uniform(20.0, 60.0, 300)
    x[7], sd[9] = math.nan, math.inf
    one = feed(x, sd).result(None)
    agg = FlowAggregate()
    agg.add(x[0], sd[0])
    agg.extend(x[1:150], sd[1:150])
    agg.extend(x[150:], sd[150:])
    both = agg.result(None)
    assert agg.skipped == 1
    for key in ("n", "mean", "std", "weighted_mean", "chi2", "dof"):
        assert getattr(both, key) == pytest.approx(getattr(one, key), rel=1e-12), key
    with pytest.raises(ParameterError, match="same length"):
        agg.extend(x, sd[:3])


def test_geometry_response_sees_a_bias_that_moves_with_the_orbit_centre():
    from angvel.instrument.regress.evaluate import geometry_response

    rng = np.random.default_rng(2)
    n = 9000
    true = rng.uniform(100.0, 800.0, n)
    D, phi = np.sqrt(rng.uniform(300.0 ** 2, 700.0 ** 2, n)), rng.uniform(0.4, 1.2, n)
    flat = geometry_response(true * (1 + 0.01 * rng.standard_normal(n)), true, D, phi)
    assert len(flat["cells"]) == 9 and flat["spread_rel"] < 0.001  # noise only: 0.01 / √1000
    tilted = true * (1 + 0.04 * (D - 500.0) / 200.0 + 0.01 * rng.standard_normal(n))
    g = geometry_response(tilted, true, D, phi)
    # cell means at about −2.8 %, 0, +2.6 % of the three D terciles: rms ≈ 2.2 %
    assert 0.015 < g["spread_rel"] < 0.03
    assert geometry_response(true[:100], true[:100], D[:100], phi[:100]) is None


def test_the_geometry_spread_widens_the_systematic_uncertainty():
    card = card_with_response(1.0)
    u0 = ResponseCalibration.from_card(card).invert(400.0)[2]
    card["metrics"]["trusted"]["geometry"] = {"spread_rel": 0.02, "cells": []}
    cal = ResponseCalibration.from_card(card)
    assert cal.invert(400.0)[2] == pytest.approx(math.hypot(u0, 0.02), rel=1e-9)
    assert "geometry spread" in cal.source


def tilted_card(slope_per_px: float, n: int = 9000, interaction: float = 0.0, seed: int = 3) -> tuple[dict, dict]:
    """A card with a unit response whose held-out estimates read (D − 500)·slope high (plus an
    optional bias that changes sign with Ω across the D range), and the geometry response."""
    from angvel.instrument.regress.evaluate import geometry_response

    rng = np.random.default_rng(seed)
    true = rng.uniform(100.0, 800.0, n)
    D, phi = rng.uniform(480.0, 520.0, n), rng.uniform(0.73, 0.84, n)
    e = slope_per_px * (D - 500.0) + interaction * np.sign(D - 500.0) * np.sign(true - 450.0)
    pred = true * (1.0 + e + 0.02 * rng.standard_normal(n))
    g = geometry_response(pred, true, D, phi)
    card = card_with_response(1.0)
    card["metrics"]["trusted"]["geometry"] = g
    return card, g


def test_the_geometry_fit_recovers_a_bias_linear_in_the_axis_distance():
    """e = (D − 500)/500, as a model that assumes D = 500 px: the quadratic's D slope is
    1/500 per px, nothing is left over for the lack of fit, and b(D) follows the line."""
    from angvel.instrument.regress.aggregate import GeometryResponse

    card, g = tilted_card(1.0 / 500.0)
    fit = GeometryResponse.from_card(card)
    assert fit is not None and g["fit"]["lack_of_fit_rel"] < 0.002
    for D in (485.0, 500.0, 515.0):
        assert fit.bias(D, math.pi / 4) - fit.mean_rel_error == pytest.approx((D - 500.0) / 500.0 - 0.0, abs=0.0015)


def test_a_stated_axis_corrects_the_mean_and_its_tolerance_widens_the_interval():
    from angvel.instrument.regress.aggregate import AxisGeometry

    card, _ = tilted_card(1.0 / 500.0)
    cal = ResponseCalibration.from_card(card)
    exact = AxisGeometry(505.0, math.pi / 4)
    omega, _, u_exact = cal.invert(1.01 * 400.0, exact)
    assert omega == pytest.approx(400.0, rel=0.003)  # 1 % high at D = 505 px: corrected
    _, _, u_tol = cal.invert(1.01 * 400.0, AxisGeometry(505.0, math.pi / 4, D_tolerance=10.0))
    # a uniform ± 10 px on a slope of 0.2 %/px: ± 2 %/√3 more
    assert u_tol == pytest.approx(math.hypot(u_exact, 0.02 / math.sqrt(3.0)), rel=0.05)
    # without a stated axis: the spread over the held-out geometries, and no correction
    omega0, _, u0 = cal.invert(1.01 * 400.0)
    assert omega0 == pytest.approx(404.0, rel=0.003) and u0 > u_exact
    assert "no axis geometry stated" in cal.geometry_term(None)[2]


def test_an_axis_outside_the_held_out_geometry_falls_back_to_the_spread():
    from angvel.instrument.regress.aggregate import AxisGeometry

    card, g = tilted_card(1.0 / 500.0)
    cal = ResponseCalibration.from_card(card)
    for outside in (AxisGeometry(530.0, math.pi / 4), AxisGeometry(515.0, math.pi / 4, D_tolerance=10.0),
                    AxisGeometry(500.0, 1.2)):
        factor, u, how = cal.geometry_term(outside)
        assert factor == 1.0 and u == pytest.approx(g["spread_rel"]) and "not inside" in how


def test_the_lack_of_fit_sees_a_geometry_bias_that_changes_with_omega():
    """A ±1 % bias whose sign follows D − 500 px and Ω − 450 rad/s: a quadratic in D and φ
    cannot hold it, and the lack of fit over (D, φ, Ω) cells says about how much."""
    _, g = tilted_card(0.0, interaction=0.01)
    assert 0.006 < g["fit"]["lack_of_fit_rel"] < 0.012


@pytest.mark.parametrize("bad", [dict(D_tolerance=-1.0), dict(phi_tolerance=-0.1), dict(D=float("nan"))])
def test_a_bad_axis_geometry_is_refused(bad):
    from angvel.instrument.regress.aggregate import AxisGeometry

    args = dict(D=500.0, phi=0.78, **bad) if "D" not in bad else dict(phi=0.78, **bad)
    with pytest.raises(ParameterError):
        AxisGeometry(**args)


def test_every_bundled_flow_model_card_has_a_geometry_fit():
    from angvel.instrument.regress.aggregate import GeometryResponse

    for name in ("default", "solid-body"):
        card = json.loads(bundled_model_path(name).with_suffix(".json").read_text())
        fit = GeometryResponse.from_card(card)
        assert fit is not None and fit.D_range[0] < 500.0 < fit.D_range[1], name
