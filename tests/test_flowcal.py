"""The stated flow's response by simulation (instrument/regress/flowcal.py): the inversion on
responses whose truth is known, its refusals, a real simulated point and its cache, the run
check's rate of uncertain estimates from a simulated flow, and the aggregate's interval from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.aggregate import AxisGeometry, FlowAggregate
from angvel.instrument.regress.errors import ModelError
from angvel.instrument.regress.flowcal import (
    MAX_STEPS,
    STEP,
    FlowCalibrationSettings,
    FlowPoint,
    FlowSimulation,
    calibrate,
    carried_to_probe,
    round_significant,
)
from angvel.instrument.regress.runcheck import BurstSummary, ModelExpectation, RunCheck
from angvel.instrument.sim.scene import load_scene


def responder(m, rel_sem=0.003, n=800):
    """A simulate(Ω) whose mean estimate is exactly m(Ω), with a stated relative standard error."""
    calls = []

    def simulate(omega):
        calls.append(omega)
        mean = m(omega)
        return FlowPoint(omega=omega, n_transits=1000, n_estimates=n + 100, n=n, mean=mean,
                         std=rel_sem * mean * math.sqrt(n), uncertain=100)

    return simulate, calls


@pytest.mark.parametrize("start", [250.0, 390.0, 400.0, 700.0])
@pytest.mark.parametrize("m, slope", [
    (lambda w: 1.016 * w, 1.016),                       # proportional: a model reading 1.6 % high
    (lambda w: 455.7 + 2.4 * (w - 400.0), 2.4),           # steep: the selection of unflagged estimates moves with Ω
    (lambda w: 400.0 * (w / 400.0) ** 0.6, 0.6),          # shallow and curved
])
def test_the_inverse_of_a_known_response_from_any_start(start, m, slope):
    """The flow's Ω is the one whose response is the run's mean, found from a stated Ω far
    off as well as near; dΩ/dΩ̄ is the inverse of the response's slope there."""
    simulate, calls = responder(m)
    truth = 400.0
    cal = calibrate(m(truth), simulate, simulate(start), "solid-body")
    assert cal.omega == pytest.approx(truth, rel=2e-3)
    assert cal.slope == pytest.approx(1.0 / slope, rel=0.06)
    assert cal.converged and 3 <= len(cal.points) <= MAX_STEPS
    assert all(p.omega == round_significant(p.omega) for p in cal.points[1:])
    # the line is drawn through three points STEP apart around the answer
    near = sorted(p.omega for p in cal.points if abs(p.omega - truth) <= 2 * STEP * truth)
    assert len(near) >= 3 and min(near) <= cal.omega <= max(near)
    assert 0.0 < cal.u_sim < 0.01


def test_the_simulations_uncertainty_is_the_lines_inverse_prediction():
    """Three points at 0.3 % on a straight response: the inverse prediction's standard error,
    divided by the slope — smaller for a steeper response — with the line's level as uncertain
    as one point (the points share a seed, so their errors move together)."""
    for slope in (1.0, 3.0):
        simulate, _ = responder(lambda w, s=slope: 400.0 + s * (w - 400.0), rel_sem=0.003)
        cal = calibrate(410.0, simulate, simulate(400.0), "free-vortex")
        x = np.array([p.omega for p in cal.points])
        y = np.array([p.mean for p in cal.points])
        w = 1 / (0.003 * y) ** 2
        xw = np.sum(w * x) / w.sum()
        level = np.sum(w * 0.003 * y) / w.sum()  # ≈ one point's standard error, not 1/√Σw
        var = (level ** 2 + (cal.omega - xw) ** 2 / np.sum(w * (x - xw) ** 2)) / slope ** 2
        assert level ** 2 > 2.5 / w.sum()
        assert cal.omega == pytest.approx(400.0 + 10.0 / slope, rel=1e-9)
        assert cal.u_sim == pytest.approx(math.sqrt(var) / cal.omega, rel=1e-6)
        assert cal.slope == pytest.approx(1.0 / slope, rel=1e-9)


def test_points_that_scatter_about_the_line_widen_its_uncertainty():
    """A response with a kink at the middle point: the points lie off any straight line by more
    than their errors, and the uncertainty grows by the Birge ratio √(χ²/dof)."""
    straight, _ = responder(lambda w: 400.0 + 2.0 * (w - 400.0), rel_sem=0.002)
    kinked, _ = responder(lambda w: 400.0 + (3.0 if w < 400 else 1.0) * (w - 400.0) + (15.0 if w == 400 else 0.0),
                          rel_sem=0.002)
    a = calibrate(405.0, straight, straight(400.0), "free-vortex")
    b = calibrate(405.0, kinked, kinked(400.0), "free-vortex")
    assert b.u_sim > 3 * a.u_sim


def test_a_response_that_does_not_rise_cannot_be_inverted():
    simulate, _ = responder(lambda w: 800.0 - w)
    with pytest.raises(ModelError, match="does not increase"):
        calibrate(420.0, simulate, simulate(400.0), "solid-body")


def test_a_point_without_an_unflagged_estimate_is_refused():
    empty = FlowPoint(omega=400.0, n_transits=100, n_estimates=100, n=0, mean=0.0, std=0.0, uncertain=100)
    with pytest.raises(ModelError, match="no unflagged estimate"):
        calibrate(400.0, lambda w: empty, empty, "solid-body")


def test_the_search_stops_at_max_steps_and_says_it_did_not_converge():
    """A response far flatter than the first point's ratio says: the line puts the answer
    beyond its three points each time, until max_steps points are spent; the result says so."""
    simulate, calls = responder(lambda w: 400.0 + 0.05 * (w - 400.0))
    cal = calibrate(440.0, simulate, simulate(400.0), "solid-body", max_steps=4)
    assert len(cal.points) == 4 and len(calls) == 4
    assert not cal.converged and "NOT converged in 4 points" in cal.note


@pytest.mark.parametrize("mean", [0.0, -1.0, math.nan, math.inf])
def test_bad_means_are_refused(mean):
    simulate, _ = responder(lambda w: w)
    with pytest.raises(ParameterError, match="mean estimate"):
        calibrate(mean, simulate, simulate(400.0), "solid-body")


def test_bad_settings_are_refused():
    with pytest.raises(ParameterError, match="n_transits"):
        FlowCalibrationSettings(n_transits=0)
    with pytest.raises(ParameterError, match="max_steps"):
        FlowCalibrationSettings(max_steps=2)
    simulate, _ = responder(lambda w: w)
    with pytest.raises(ParameterError, match="max_steps"):
        calibrate(400.0, simulate, simulate(400.0), "solid-body", max_steps=2)


@pytest.mark.parametrize("x, digits, expect", [(401.2345, 4, 401.2), (0.0123456, 3, 0.0123), (12345.0, 2, 12000.0)])
def test_round_significant(x, digits, expect):
    assert round_significant(x, digits) == pytest.approx(expect, rel=1e-12)


def test_a_flow_of_independent_orbits_has_nothing_to_simulate():
    paper = load_scene("paper")
    with pytest.raises(ParameterError, match="no flow about one axis"):
        FlowSimulation(object(), paper, paper, "fast")


def test_the_stated_flow_is_scaled_to_its_omega_at_the_probe():
    """A Rankine vortex whose core misses the probe: Ω(D) = Ω₀ (R_core/D)², and the point at Ω
    has Ω at the probe, not Ω₀, equal to Ω."""
    paper = load_scene("paper")
    scene = paper.with_flow({"kind": "rankine", "omega": 400.0, "axis_D": 700.0, "core_radius": 600.0})
    sim = FlowSimulation(object(), scene, paper, "fast")
    assert sim.stated_omega == pytest.approx(400.0 * (600 / 700) ** 2)
    assert sim.scene_at(250.0).flow.velocity.probe_omega == pytest.approx(250.0)
    with pytest.raises(ParameterError):
        sim.point(-5.0)


@pytest.mark.parametrize("axis_D", [1.0, 500.0, 5000.0])
def test_estimates_are_carried_to_the_probe_by_the_flows_own_law(axis_D):
    """Particles at R with the flow's exact Ω(R) all give Ω(D): the free vortex's α/D², the
    Rankine core's Ω₀ on either side of R_core, the solid body's Ω₀; an unusable R̂ gives NaN."""
    from angvel.instrument.sim.flow import FlowField

    R = np.array([0.5, 0.9, 1.0, 1.1, 2.0, 7.5]) * axis_D
    for flow in (FlowField("free-vortex", 400.0, axis_D=axis_D), FlowField("solid-body", 400.0, axis_D=axis_D),
                 FlowField("rankine", 400.0, axis_D=axis_D, core_radius=axis_D),
                 FlowField("rankine", 400.0, axis_D=axis_D, core_radius=0.7 * axis_D)):
        q = carried_to_probe(flow, flow.omega_at(R), R)
        np.testing.assert_allclose(q, flow.probe_omega, rtol=1e-12)
    fv = FlowField("free-vortex", 400.0, axis_D=axis_D)
    np.testing.assert_allclose(carried_to_probe(fv, 100.0, 2.0 * axis_D), 400.0)  # (R̂/D)² = 4
    bad = carried_to_probe(fv, np.array([400.0, 400.0, 400.0]), np.array([0.0, -3.0, np.nan]))
    assert np.isnan(bad).all()
    with pytest.raises(Exception, match="orbits"):
        carried_to_probe(FlowField(), 400.0, 500.0)


@pytest.mark.slow
def test_a_free_vortex_point_carried_to_the_probe_scatters_less_than_its_estimates(tmp_path):
    """300 transits of the bench's free vortex at 400 rad/s through the default model: its
    particles' Ω spans ~4× across the probe, but carried to the probe by the flow's law through
    R̂ the estimates scatter by less than half as much, near Ω(D)."""
    from angvel.instrument.regress.runtime import resolve_model

    paper = load_scene("paper")
    scene = paper.with_flow({"kind": "free-vortex", "omega": 400.0})
    model = resolve_model("default")
    sim = FlowSimulation(model, scene, paper, "fast", n_transits=300, cache_dir=tmp_path, workers=1)
    p = sim.point(400.0)
    raw = replace_carry(sim)  # the same point without carrying, for comparison
    assert p.n > 100 and raw.n == p.n
    assert p.std / p.mean < 0.6 * raw.std / raw.mean
    assert 0.8 * 400 < p.mean < 1.4 * 400


def replace_carry(sim):
    """``sim``'s point at 400 rad/s with the estimates averaged as they are (R̂ = D for all)."""
    import dataclasses

    class Raw(FlowSimulation):
        def carry(self, omega, R):
            return np.asarray(omega, dtype=np.float64) * np.isfinite(np.asarray(R, dtype=np.float64))

    fields = {f.name: getattr(sim, f.name) for f in dataclasses.fields(sim)}
    fields["cache_dir"] = None
    return Raw(**fields).point(400.0)


@pytest.mark.slow
def test_a_simulated_point_of_the_solid_body_flow_and_its_cache(tmp_path):
    """200 transits of the bench's solid-body flow through the default model: its estimates
    near 400 rad/s, some less certain than the trust limit (told what the paper scene states,
    about 9 %; the previous default, told nothing, a third); the second call comes from the
    cache with the same numbers."""
    from angvel.instrument.regress.runtime import resolve_model

    paper = load_scene("paper")
    scene = paper.with_flow({"kind": "solid-body", "omega": 400.0})
    sim = FlowSimulation(resolve_model("default"), scene, paper, "fast", n_transits=200, cache_dir=tmp_path, workers=1)
    p = sim.point(400.0)
    assert p.n_estimates >= 190 and 100 <= p.n <= p.n_estimates
    assert p.mean == pytest.approx(400.0, rel=0.05) and p.ratio_sem_rel < 0.02
    assert 0.03 < p.uncertain_fraction < 0.3 and p.uncertain_fraction == p.uncertain / p.n_estimates
    again = sim.point(400.0)
    assert again.seconds == 0.0 and p.seconds > 0.0
    assert (again.n, again.mean, again.std, again.uncertain) == (p.n, p.mean, p.std, p.uncertain)
    assert list(tmp_path.glob("flowpoint-*.json")) and not list(tmp_path.glob("*.h5"))


def summaries(n, rng, uncertain):
    return [BurstSummary(noise_sigma=2.0, peak_snr=100.0, duration=3e-3, n_samples=200,
                         uncertain=bool(rng.random() < uncertain)) for _ in range(n)]


def warn(check, source):
    return [w for w in (check.add(b) for b in source) if w]


def test_the_run_check_expects_the_simulated_flows_rate_of_uncertain_estimates():
    """A flow at one geometry whose model is unsure of 36 % of its bursts: the card's 10 % warns
    about every such run; the simulated flow's rate does not, and still warns at 60 %."""
    card = ModelExpectation(model="m", noise_std=None, peak_snr=None, duration=None, n_samples=None,
                            uncertain_rate=0.1)
    flow = card.for_flow(0.36, 1000, "solid-body")
    assert flow.uncertain_rate == 0.36 and flow.uncertain_n == 1000
    for seed in range(5):
        assert warn(RunCheck(card), summaries(600, np.random.default_rng(seed), 0.36))
        assert warn(RunCheck(flow), summaries(2000, np.random.default_rng(seed), 0.36)) == []
    (w,) = warn(RunCheck(flow), summaries(600, np.random.default_rng(9), 0.6))
    assert "for the stated solid-body flow, simulated 36 %" in w
    with pytest.raises(ParameterError):
        card.for_flow(1.5, 1000, "solid-body")
    with pytest.raises(ParameterError):
        card.for_flow(0.3, 0, "solid-body")


def test_the_flows_interval_from_a_simulated_calibration():
    """The simulated calibration replaces the card's: its Ω, the Student-t half-width through
    its slope, and its uncertainty with the model's scene spread and the axis tolerance."""
    from angvel.instrument.regress.aggregate import ResponseCalibration

    rng = np.random.default_rng(4)
    agg = FlowAggregate()
    agg.extend(rng.normal(406.0, 32.0, 300), np.full(300, 30.0))
    simulate, _ = responder(lambda w: 1.016 * w)
    cal = calibrate(agg.mean, simulate, simulate(400.0), "solid-body")
    card = ResponseCalibration(np.array([0.0, 0.0, 1.0, 0.0]), np.zeros((4, 4)), (50.0, 800.0), 0.01, "test")
    f = agg.result(card, simulated=cal)
    assert f.calibrated and f.omega == cal.omega and f.simulation["points"]
    assert f.systematic_rel == pytest.approx(math.hypot(cal.u_sim, 0.01))
    t_half = f.t_high - f.mean
    half = math.hypot(t_half * cal.slope, 1.959963984540054 * f.systematic_rel * f.omega)
    assert (f.low, f.high) == pytest.approx((f.omega - half, f.omega + half))
    assert f.to_json()["calibrated_by"] == "simulation"
    # a tolerance on the axis without a geometry fit in the card: the card's whole geometry spread
    card2 = ResponseCalibration(card.coefficients, card.covariance, card.omega_range, 0.01, "test", geometry_spread=0.03)
    f2 = agg.result(card2, simulated=cal, geometry=AxisGeometry(500.0, 0.785, 20.0, 0.0))
    assert f2.systematic_rel == pytest.approx(math.hypot(cal.u_sim, 0.01, 0.03))
    other = FlowAggregate()
    other.add(300.0, 10.0)
    other.add(310.0, 10.0)
    with pytest.raises(ParameterError, match="not this aggregate"):
        other.result(card, simulated=cal)


def test_a_mean_over_every_estimate_is_calibrated_with_every_simulated_estimate():
    """--include-flagged: the run's mean is over all its estimates, so the points' must be (the
    unflagged ones of the free vortex read 20 % lower than all of them at 300 rad/s)."""
    def simulate(omega):
        return FlowPoint(omega=omega, n_transits=300, n_estimates=300, n=160, mean=0.95 * omega, std=30.0,
                         uncertain=140, mean_all=1.25 * omega, std_all=40.0)

    run_mean = 1.25 * 300.0
    every = calibrate(run_mean, simulate, simulate(300.0), "free-vortex", include_flagged=True)
    assert every.omega == pytest.approx(300.0, rel=1e-9) and every.over_all
    assert every.points[0].n == 300 and every.to_json()["statistic"].startswith("every estimate, carried")
    unflagged = calibrate(run_mean, simulate, simulate(300.0), "free-vortex")
    assert unflagged.omega == pytest.approx(run_mean / 0.95, rel=1e-9) and not unflagged.over_all
