"""The information limit: the Cramér–Rao bound on Ω of a burst (instrument/information.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import least_squares

from angvel.instrument.errors import ParameterError
from angvel.instrument.information import (
    DEFAULT_NUISANCES,
    NUISANCES,
    ORBIT_PARAMETERS,
    BurstParameters,
    InformationLimit,
    fisher_information,
    omega_bound_from_fisher,
    scene_limit,
)
from angvel.instrument.sim.beams import RingBeam
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory


@pytest.fixture(scope="module")
def paper():
    return load_scene("paper")


@pytest.fixture(scope="module")
def every_unknown(paper):
    return InformationLimit(paper, NUISANCES)


#: Finite-difference half-steps per parameter: small for the spline's smooth directions; the
#: particle radius moves the disc kernel's sub-pixel coverage, smooth only above ~0.1 px.
STEPS = {"omega": 1e-3, "theta0": 1e-6, "R": 1e-3, "centre_x": 1e-3, "centre_y": 1e-3,
         "amplitude": 1e-6, "offset": 1e-3, "particle_radius": 0.5, "waist": 0.01}


@pytest.mark.parametrize("orbit", [dict(R=400, D=420, phi=0.6, omega=300), dict(R=120, D=0, phi=0, omega=-1000),
                                   dict(R=920, D=700, phi=3 * math.pi / 8, omega=50)])
def test_every_jacobian_column_matches_finite_differences(every_unknown, orbit):
    model = every_unknown.model
    p = model.parameters_of(ArcTrajectory(**orbit))
    names = every_unknown.parameters
    _, J, _ = model.mean_and_jacobian(p, names)
    for i, n in enumerate(names):
        v = p.vector(names)
        up, down = v.copy(), v.copy()
        up[i] += STEPS[n]
        down[i] -= STEPS[n]
        fd = (model.mean(p.with_vector(names, up)) - model.mean(p.with_vector(names, down))) / (2 * STEPS[n])
        scale = np.max(np.abs(J[:, i]))
        assert scale > 0, n
        assert np.max(np.abs(fd - J[:, i])) < 2e-3 * scale, n


def test_smooth_signal_passes_through_the_simulators_samples(paper, every_unknown):
    tr = ArcTrajectory(R=400, D=420, phi=0.6, omega=300)
    p = every_unknown.model.parameters_of(tr)
    _, power = Simulator(paper).clean_power(tr)
    mu = every_unknown.model.mean(p)
    assert mu.shape == power.shape
    assert np.max(np.abs(mu - power)) < 1e-3 * power.max()


def test_the_bound_scales_as_one_over_snr(paper):
    tr = ArcTrajectory(R=400, D=420, phi=0.6, omega=300)
    base = InformationLimit(paper).bound_of(tr)
    noisier = InformationLimit(paper).bound_of(tr, noise_std=4 * paper.detector.noise_std)
    brighter = InformationLimit(paper.with_detector(gain=10.0, noise_std=10 * paper.detector.noise_std)).bound_of(tr)
    stronger = InformationLimit(paper.with_detector(gain=3.0)).bound_of(tr)
    assert base.bounded and 0 < base.omega_std < math.inf
    assert noisier.omega_std == pytest.approx(4 * base.omega_std, rel=1e-9)
    assert brighter.omega_std == pytest.approx(base.omega_std, rel=1e-9)
    assert stronger.omega_std == pytest.approx(base.omega_std / 3, rel=1e-9)
    assert noisier.snr == pytest.approx(base.snr / 4, rel=1e-9)


def test_more_unknowns_never_lower_the_bound(paper):
    tr = ArcTrajectory(R=400, D=420, phi=0.6, omega=300)
    stds = [InformationLimit(paper, nu).bound_of(tr).omega_std
            for nu in [(), ("amplitude", "offset"), DEFAULT_NUISANCES, NUISANCES]]
    assert all(a <= b * (1 + 1e-9) for a, b in zip(stds, stds[1:]))
    assert stds[-1] > stds[0]  # the nuisances do take information from Ω


def test_shot_noise_and_the_adc_add_to_the_variance(paper):
    tr = ArcTrajectory(R=400, D=420, phi=0.6, omega=300)
    white = InformationLimit(paper).bound_of(tr).omega_std
    shot = InformationLimit(paper.with_detector(shot_counts_per_unit=0.5)).bound_of(tr).omega_std
    adc = InformationLimit(paper.with_detector(adc_bits=6, adc_range=(0.0, 1200.0))).bound_of(tr).omega_std
    assert shot > white and adc > white


@pytest.mark.slow
def test_the_bound_matches_the_spread_of_a_maximum_likelihood_fit_of_the_simulator(paper):
    """A concentric orbit, once round, simulated by the simulator itself with white noise and
    fitted by least squares (the ML estimate for Gaussian noise) over Ω, θ₀, amplitude and
    offset (R and the centre known: on a concentric orbit R only scales the burst, as the
    amplitude does): the spread of Ω̂ over noise draws matches the bound from the same unknowns."""
    scene = paper.with_detector(noise_std=20.0)
    model = InformationLimit(scene).model
    tr = ArcTrajectory(R=150.0, D=0.0, phi=0.0, omega=300.0)
    p = model.parameters_of(tr)
    names = ("omega", "theta0", "amplitude", "offset")
    sigma = scene.detector.noise_std
    _, J, P = model.mean_and_jacobian(p, names)
    bound, _ = omega_bound_from_fisher(fisher_information(J, model.variance(p, P)))
    sim = Simulator(scene)
    x0 = p.vector(names)
    rng = np.random.default_rng(7)
    estimates = []
    for _ in range(150):
        data = sim.transit(tr, rng).signal

        def residual(v):
            return (model.mean(p.with_vector(names, v)) - data) / sigma

        def jac(v):
            return model.mean_and_jacobian(p.with_vector(names, v), names)[1] / sigma

        fit = least_squares(residual, x0, jac=jac, method="lm")
        assert fit.success
        estimates.append(fit.x[0])
    spread = float(np.std(estimates, ddof=1))
    # 150 draws: the sample std is within ±12 % of the true one at 2σ
    assert spread == pytest.approx(bound, rel=0.2)
    assert abs(np.mean(estimates) - tr.omega) < 3 * bound


def test_a_noiseless_detector_has_no_finite_bound_and_says_so(paper):
    b = InformationLimit(paper.with_detector(noise_std=0.0)).bound_of(ArcTrajectory(R=400, D=420, phi=0.6, omega=300))
    assert not b.bounded and b.omega_std == 0.0 and "noiseless" in b.reason
    assert b.to_json()["snr"] is None


def test_too_few_samples_say_so(paper):
    fast = paper.with_fs(2000.0)  # Ω = 1000 rad/s at R = 400 px: a handful of samples on the petals
    b = InformationLimit(fast).bound_of(ArcTrajectory(R=400, D=420, phi=0.6, omega=1000))
    assert not b.bounded and "too few samples" in b.reason and b.omega_std == math.inf
    assert b.signal_samples < len(b.parameters)
    assert b.to_json()["omega_std"] is None


def test_an_orbit_beyond_the_critical_radius_says_so(paper):
    tr = ArcTrajectory(R=900, D=900, phi=0.5, omega=100)
    within = InformationLimit(paper).bound_of(tr)
    beyond = InformationLimit(paper, critical_radius=800.0).bound_of(tr)
    assert within.bounded
    assert not beyond.bounded and "R_c" in beyond.reason
    assert beyond.omega_std == pytest.approx(within.omega_std)  # the local value is still reported


def test_a_signal_that_barely_changes_with_omega_has_no_bound(paper):
    ring = replace(paper, beam=RingBeam(l=4, w0=paper.beam.w0))
    # a ring about its own axis: only the pixel grid's slight anisotropy changes with θ
    b = InformationLimit(ring).bound_of(ArcTrajectory(R=133.0, D=0.0, phi=0.0, omega=300))
    assert not b.bounded and "barely changes" in b.reason and b.omega_std > 300


def test_fisher_helpers():
    J = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    F = fisher_information(J, np.array([1.0, 4.0, 1.0]))
    assert F == pytest.approx(np.array([[2.0, 1.0], [1.0, 2.0]]))
    std, kept = omega_bound_from_fisher(F)
    assert std == pytest.approx(math.sqrt(np.linalg.inv(F)[0, 0]))
    assert kept == pytest.approx(0.75)
    # a nuisance the signal does not depend on takes nothing from Ω
    std0, kept0 = omega_bound_from_fisher(np.array([[4.0, 0.0], [0.0, 0.0]]))
    assert std0 == pytest.approx(0.5) and kept0 == 1.0
    # Ω's column equal to another's: not identifiable
    assert omega_bound_from_fisher(np.ones((2, 2)))[0] == math.inf
    with pytest.raises(ParameterError, match="variances"):
        fisher_information(J, np.array([1.0, 0.0, 1.0]))


@pytest.mark.parametrize("bad", [dict(omega=0.0), dict(R=-1.0), dict(theta0=math.nan), dict(n_samples=0),
                                 dict(amplitude=0.0), dict(particle_radius=math.inf)])
def test_bad_burst_parameters_are_refused_by_name(bad):
    good = dict(omega=300.0, theta0=0.0, R=400.0, centre_x=300.0, centre_y=200.0, n_samples=100)
    with pytest.raises(ParameterError, match=next(iter(bad))):
        BurstParameters(**{**good, **bad})


def test_bad_settings_are_refused_by_name(paper):
    with pytest.raises(ParameterError, match="gain_drift"):
        InformationLimit(paper, ("gain_drift",))
    with pytest.raises(ParameterError, match="critical_radius"):
        InformationLimit(paper, critical_radius=0.0)
    with pytest.raises(ParameterError, match="noise_std"):
        InformationLimit(paper).bound_of(ArcTrajectory(R=400, D=420, phi=0.6, omega=300), noise_std=-1.0)
    with pytest.raises(ParameterError, match="unknown burst parameter"):
        InformationLimit(paper).model.mean_and_jacobian(
            BurstParameters(300.0, 0.0, 400.0, 300.0, 200.0, 10), ("omega", "speed"))
    with pytest.raises(ParameterError, match="n_transits"):
        scene_limit(paper, 0, np.random.default_rng(0))
    with pytest.raises(ParameterError, match="Generator"):
        scene_limit(paper, 5, 1)  # type: ignore[arg-type]


def test_scene_limit_bins_like_fig5_and_repeats_from_its_seed(paper):
    a = scene_limit(paper, 60, np.random.default_rng(3))
    b = scene_limit(paper, 60, np.random.default_rng(3))
    assert a.to_json() == b.to_json()
    assert len(a.bins) == 25 and sum(x["count"] for x in a.bins) + sum(a.unbounded.values()) == len(a.bounds)
    assert a.average_relative_50_800 is not None and 0 < a.average_relative_50_800 < 1
    for x in a.bins:
        assert ("rms_relative" in x) != ("reason" in x)
    one = scene_limit(paper, 1, np.random.default_rng(3))
    assert len(one.bounds) == 1
    assert a.nuisances == DEFAULT_NUISANCES and a.bounds[0].parameters[: len(ORBIT_PARAMETERS)] == ORBIT_PARAMETERS


@pytest.mark.slow
def test_evaluate_prints_each_models_spread_beside_the_bound_on_the_same_transits(tmp_path, capsys):
    import json

    from angvel.instrument.cli import main as angvel

    out = tmp_path / "eval"
    assert angvel(["evaluate", "--model", "default", "--n-bursts", "30", "--seed", "9002", "--workers", "1",
                   "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "CRB σ/Ω" in printed and "information limit (local Cramér–Rao bound" in printed
    report = json.loads((out / "report.json").read_text())
    limit = report["information_limit"]
    assert limit["n_bursts"] == report["n_bursts_estimated"]  # every estimated burst has its bound
    assert sum(b["count"] for b in limit["bins"]) + sum(limit["unbounded"].values()) == limit["n_bursts"]
    with_bound = [b for b in report["bins"] if "bound_rms_relative" in b]
    assert with_bound and all(0 < b["bound_rms_relative"] < 1 for b in with_bound)
    # the limit is compared with the error spread, not the Fig. 5 spread (which adds the bins' width)
    assert report["limit_ratio"] == pytest.approx(
        report["average_relative_error_spread_50_800"] / limit["average_relative_50_800"])
    assert "× the limit (the Fig. 5 spread adds the bins' own width of true Ω" in printed
    assert angvel(["evaluate", "--model", "default", "--n-bursts", "30", "--seed", "9002", "--workers", "1",
                   "--out", str(out), "--no-limit"]) == 0
    assert "CRB" not in capsys.readouterr().out
    assert "information_limit" not in json.loads((out / "report.json").read_text())
