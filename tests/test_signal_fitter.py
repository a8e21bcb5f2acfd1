"""The multi-Gaussian fitter (paper Sec. 4.1.2) and the feature vector."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from angvel.instrument.errors import ParameterError
from angvel.instrument.signal import fitter as F
from angvel.instrument.signal.analysis import analyze_burst
from angvel.instrument.signal.detector import detect_bursts
from angvel.instrument.signal.features import FeatureSchema, feature_vector
from angvel.instrument.signal.fitter import fit_burst
from angvel.instrument.signal.presets import PRESETS, get_preset
from angvel.instrument.sim.detector import DetectorModel
from angvel.instrument.sim.sampler import sample_orbits
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.stream import FlowStream
from angvel.instrument.sim.trajectory import ArcTrajectory

BAL = PRESETS["balanced"]
SCHEMA = FeatureSchema(8)

DATA = Path(__file__).parent / "data"


def gaussians(t, h, amps, mus, sigmas):
    y = np.full_like(t, h, dtype=float)
    for a, m, s in zip(amps, mus, sigmas):
        y += a * np.exp(-(((t - m) / s) ** 2))
    return y


@pytest.mark.parametrize("preset", list(PRESETS))
def test_recovers_a_known_sum_of_gaussians(preset):
    fs = 1e5
    t = np.arange(600) / fs
    amps, mus, sigmas = [1.0, 0.6, 0.35], [1.5e-3, 2.6e-3, 4.0e-3], [3e-4, 2.5e-4, 4e-4]
    y = gaussians(t, 0.0, amps, mus, sigmas) + np.random.default_rng(1).normal(0, 0.002, t.size)
    fit = fit_burst(y, fs, 0.0, 0.002, 8, get_preset(preset))
    assert fit.accepted and fit.r2 > 0.999
    assert fit.n_gaussians >= 3
    big = np.argsort(np.abs(fit.amplitude))[::-1][:3]
    np.testing.assert_allclose(np.sort(fit.centre[big]), mus, rtol=0.02)
    np.testing.assert_allclose(fit.model(t), gaussians(t, 0.0, amps, mus, sigmas), atol=0.02)


def _paper_bursts(scene, n, seed, noise=2.0):
    sim = Simulator(scene.with_detector(noise_std=noise))
    orbits = sample_orbits(scene, n, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    out = []
    for tr in orbits.trajectories():
        out.append((tr, sim.transit(tr, rng=rng)))
    return out


def test_acceptance_over_the_training_ranges(paper_scene, paper_detector_settings):
    """Paper Sec. 4.1.2: about 80 % of bursts gave a converged fit; the floor is 80 %."""
    stream = FlowStream(paper_scene, np.random.default_rng(21), n_transits=300)
    bursts = detect_bursts(stream.read_to_end(), paper_detector_settings)
    results = [analyze_burst(b, paper_scene.fs, SCHEMA, BAL) for b in bursts]
    accepted = sum(r.accepted for r in results)
    assert accepted / len(results) >= 0.8
    for r in results:
        if r.accepted:
            assert r.fit.r2 > 0.9 and r.fit.n_gaussians <= 8
            assert np.all(np.isfinite(r.features))


@pytest.mark.parametrize("scale,offset", [(1e-3, 0.0), (4096 / 5.0, 2048.0), (1.0, -3.0)])
def test_result_does_not_depend_on_signal_units(paper_scene, scale, offset):
    (_, tr), = _paper_bursts(paper_scene, 1, seed=5)
    y = tr.signal
    ref = fit_burst(y, 1e5, 0.0, 2.0, 8, BAL)
    got = fit_burst(y * scale + offset, 1e5, offset, 2.0 * scale, 8, BAL)
    assert ref.accepted and got.accepted
    np.testing.assert_allclose(feature_vector(got, SCHEMA), feature_vector(ref, SCHEMA), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(got.amplitude, ref.amplitude * scale, rtol=1e-6)


@pytest.mark.parametrize("fixed_k", [False, True])
@pytest.mark.parametrize("n", [25, 30, 40, 50])
def test_bursts_of_25_to_50_samples(n, fixed_k):
    fs = 1e5
    t = np.arange(n, dtype=float)
    y = gaussians(t, 0.0, [1.0, 0.5], [n * 0.35, n * 0.65], [n / 10, n / 12])
    y += np.random.default_rng(n).normal(0, 0.01, n)
    fit = fit_burst(y, fs, 0.0, 0.01, 8, BAL, fixed_k=fixed_k)
    assert fit.reason in ("", F.REASON_R2, F.REASON_R2_MAXG) or fit.reason.startswith(F.REASON_NO_CONVERGENCE)
    assert fit.accepted  # these are clean enough to pass
    assert np.all(np.isfinite(fit.amplitude)) and np.all(np.isfinite(fit.centre))


def test_fewer_points_than_parameters_is_rejected():
    fit = fit_burst(np.ones(24), 1e5, 0.0, 0.1, 8, BAL)
    assert not fit.accepted and fit.reason.startswith(F.REASON_TOO_FEW)


@pytest.mark.parametrize("fixed_k", [False, True])
def test_burst_of_1e5_samples(quiet_paper_scene, fixed_k):
    # a slow particle sampled fast: the preset averages it down, the result stays in seconds
    sim = Simulator(quiet_paper_scene.with_fs(1e6))
    tr = sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=15.0), noise=False)
    assert tr.n_samples > 100_000
    fit = fit_burst(tr.signal, 1e6, 0.0, 0.0, 8, BAL, fixed_k=fixed_k)
    assert fit.accepted and fit.r2 > 0.95
    assert fit.centre.max() < tr.duration and fit.duration > 0


def test_noise_free_burst_does_not_divide_by_zero(paper_scene):
    (_, tr), = _paper_bursts(paper_scene, 1, seed=8, noise=0.0)
    fit = fit_burst(tr.signal, 1e5, 0.0, 0.0, 8, BAL)
    assert fit.accepted
    assert math.isfinite(fit.peak_snr) and fit.peak_snr > 1e4
    assert np.all(np.isfinite(feature_vector(fit, SCHEMA)))


def test_peak_snr_of_2_gives_a_result_or_a_reason(paper_scene):
    for tr_, tr in _paper_bursts(paper_scene, 10, seed=9, noise=0.0):
        y = tr.signal + np.random.default_rng(3).normal(0, tr.peak / 2.0, tr.n_samples)
        fit = fit_burst(y, 1e5, 0.0, tr.peak / 2.0, 8, BAL)
        assert fit.accepted or fit.reason
        if fit.accepted:
            assert np.all(np.isfinite(feature_vector(fit, SCHEMA)))


def test_clipped_burst(paper_scene, paper_detector_settings):
    """A burst that a ±range ADC clips at half its peak: the fitter copes with the flat top
    (finite amplitudes), but the burst is never parameterized as if the flat top were the
    particle's — the detector, told the ADC's range, rejects it as saturated, and analyzing it
    keeps that reason. The same transit through a range it stays inside is accepted."""
    from dataclasses import replace

    from angvel.instrument.signal.detector import REASON_SATURATED

    (_, tr), = _paper_bursts(paper_scene, 1, seed=10, noise=0.0)
    pad = np.zeros(3000)
    power = np.concatenate([pad, tr.power, pad])

    def through_adc(top: float) -> tuple[np.ndarray, int]:
        adc = DetectorModel(noise_std=2.0, adc_bits=12, adc_range=(-top, top))
        state = adc.new_state(1e5)
        return adc.apply(power, 1e5, np.random.default_rng(0), state), state.clipped

    def on_transit(bursts: list) -> list:  # (the detector's start-up may also pick a noise blip)
        return [b for b in bursts if b.core_stop > pad.size and b.core_start < pad.size + tr.n_samples]

    top = 0.5 * tr.peak
    y, clipped = through_adc(top)
    assert clipped > 10 and np.max(y) == pytest.approx(top)
    fit = fit_burst(y[pad.size:pad.size + tr.n_samples], 1e5, 0.0, 2.0, 8, BAL)
    assert np.all(np.isfinite(fit.amplitude))
    bursts = on_transit(detect_bursts(y, replace(paper_detector_settings, saturation_v=top)))
    assert [b.reason for b in bursts] == [REASON_SATURATED]
    res = analyze_burst(bursts[0], 1e5, SCHEMA, BAL)
    assert not res.accepted and res.reason == REASON_SATURATED and res.features is None
    # through a range four times wider nothing clips and the same transit is accepted
    wide, clipped = through_adc(4 * top)
    assert clipped == 0
    bursts = on_transit(detect_bursts(wide, replace(paper_detector_settings, saturation_v=4 * top)))
    assert [b.reason for b in bursts] == [""]
    assert analyze_burst(bursts[0], 1e5, SCHEMA, BAL).accepted


@pytest.mark.parametrize(
    "y,reason",
    [
        (np.full(200, 3.0), F.REASON_NO_SIGNAL),
        (np.empty(0), F.REASON_TOO_FEW),
        (np.array([1.0]), F.REASON_TOO_FEW),
        (np.full(200, np.nan), F.REASON_NONFINITE),
    ],
    ids=["constant", "empty", "single", "all-nan"],
)
def test_degenerate_bursts_are_rejected_with_a_reason(y, reason):
    fit = fit_burst(y, 1e5, 3.0 if reason == F.REASON_NO_SIGNAL else 0.0, 0.1, 8, BAL)
    assert not fit.accepted and fit.reason.startswith(reason)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_extreme_amplitudes_and_float32(paper_scene, scale):
    (_, tr), = _paper_bursts(paper_scene, 1, seed=12)
    ref = fit_burst(tr.signal, 1e5, 0.0, 2.0, 8, BAL)
    got = fit_burst(tr.signal * scale, 1e5, 0.0, 2.0 * scale, 8, BAL)
    np.testing.assert_allclose(feature_vector(got, SCHEMA), feature_vector(ref, SCHEMA), rtol=1e-6, atol=1e-9)
    f32 = fit_burst(tr.signal.astype(np.float32), 1e5, 0.0, 2.0, 8, BAL)
    assert f32.accepted and abs(f32.r2 - ref.r2) < 1e-3


def test_feature_schema():
    assert len(SCHEMA) == 29 and len(SCHEMA.names) == 29 and len(set(SCHEMA.names)) == 29
    assert SCHEMA.id == "angvel.features.v1/8"
    assert len(FeatureSchema(20)) == 65
    with pytest.raises(ParameterError):
        FeatureSchema(0)


def test_feature_vector_layout():
    fs = 1e5
    t = np.arange(400) / fs
    y = gaussians(t, 0.0, [0.5, 1.0], [1e-3, 2.5e-3], [2e-4, 3e-4])
    fit = fit_burst(y, fs, 0.0, 0.0, 8, BAL)
    v = feature_vector(fit, SCHEMA)
    names = SCHEMA.names
    k = fit.n_gaussians
    amps = v[names.index("amplitude_1") : names.index("amplitude_8") + 1]
    assert amps.max() == pytest.approx(1.0) and np.all(amps[k:] == 0)
    offs = v[names.index("centre_offset_2") : names.index("centre_offset_8") + 1]
    assert np.all(offs[: k - 1] >= 0) and np.all(offs[k - 1 :] == 0)
    assert v[names.index("n_gaussians_first")] == fit.n_gaussians_first
    rejected = fit_burst(np.ones(5), fs, 0.0, 0.0, 8, BAL)
    with pytest.raises(ParameterError, match="rejected"):
        feature_vector(rejected, SCHEMA)


def test_reparameterizations_use_other_tails(paper_scene, paper_detector_settings):
    stream = FlowStream(paper_scene, np.random.default_rng(31), n_transits=5)
    bursts = [b for b in detect_bursts(stream.read_to_end(), paper_detector_settings) if b.ok]
    res = analyze_burst(bursts[0], paper_scene.fs, SCHEMA, PRESETS["accurate"])
    assert res.accepted and 1 <= len(res.reparam_features) <= 2
    assert not np.array_equal(res.reparam_features[0], res.features)


def test_unknown_preset():
    with pytest.raises(ParameterError, match="known: fast, balanced, accurate"):
        get_preset("fastest")


@pytest.mark.parametrize("fixed_k", [False, True])
@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(min_value=-1e12, max_value=1e12), st.sampled_from([np.nan, np.inf, -np.inf])),
        min_size=0,
        max_size=400,
    ),
    st.floats(min_value=-10, max_value=10),
    st.floats(min_value=0, max_value=10),
)
def test_fuzz_fitter_never_raises(fixed_k, values, level, sigma):
    y = np.array(values, dtype=np.float64)
    with np.errstate(all="ignore"):
        fit = fit_burst(y, 1e5, level, sigma, 8, PRESETS["fast"], fixed_k=fixed_k)
    if fit.accepted:
        assert fit.r2 > 0.9
        assert np.all(np.isfinite(fit.amplitude)) and np.all(np.isfinite(fit.centre)) and np.all(np.isfinite(fit.width))
    else:
        assert fit.reason


def test_feature_schema_v2_appends_the_burst_shape():
    v2 = FeatureSchema(8, version=2)
    assert len(v2) == 62 and v2.id == "angvel.features.v2/8"
    assert FeatureSchema.from_id(v2.id) == v2 and FeatureSchema.from_id(SCHEMA.id) == SCHEMA
    with pytest.raises(ParameterError):
        FeatureSchema.from_id("something/8")
    fs = 1e5
    t = np.arange(400) / fs
    y = gaussians(t, 0.0, [0.5, 1.0], [1e-3, 2.5e-3], [2e-4, 3e-4])
    fit = fit_burst(y, fs, 0.0, 0.0, 8, BAL)
    v = feature_vector(fit, v2, core=y[50:350], fs=fs)
    np.testing.assert_array_equal(v[:29], feature_vector(fit, SCHEMA))
    shape = v[29:61]
    assert shape.max() == pytest.approx(1.0) and np.argmax(shape) > 16  # the larger peak comes second
    assert v[61] == pytest.approx(np.log(300 / fs))
    with pytest.raises(ParameterError, match="v2 needs"):
        feature_vector(fit, v2)


@pytest.mark.parametrize("sigma", [0.0, 1e-3, 0.05])
def test_fixed_k_uses_every_slot_whatever_the_noise(sigma):
    """Schema v3's fit: K = 2|l| even where the paper's rule stops early (a noise-free sum of
    two Gaussians converges with 2), and K of the first fit counts peaks relative to the peak."""
    fs = 1e5
    t = np.arange(400) / fs
    y = gaussians(t, 0.0, [0.5, 1.0], [1e-3, 2.5e-3], [2e-4, 3e-4])
    y = y + np.random.default_rng(4).normal(0.0, sigma, t.size) if sigma else y
    paper = fit_burst(y, fs, 0.0, sigma, 8, BAL)
    fixed = fit_burst(y, fs, 0.0, sigma, 8, BAL, fixed_k=True)
    assert fixed.accepted and fixed.baseline == 0.0 and fixed.n_gaussians >= paper.n_gaussians
    assert fixed.r2 >= paper.r2 - 1e-6
    if sigma < 0.01:  # peak SNR ≥ 1000: no noise bump is a seed peak
        assert fixed.n_gaussians == 8 and fixed.n_gaussians_first == 2
    if sigma == 0.0:
        assert paper.n_gaussians < 8


def _fits_with_a_cluttered_heap(samples, noise, fs, rounds=30):
    """The distinct fits (widths and amplitudes, bit for bit) of one burst, each fitted while
    a different, seeded set of arrays filled with 0, ±1e300 or 3 lies around it in the heap."""
    rng = np.random.default_rng(1)
    fits = set()
    for r in range(rounds):
        fill = (0.0, 1e300, -1e300, 3.0)[r % 4]
        clutter = [np.full(int(k), fill) for k in rng.integers(1, 5000, size=int(rng.integers(0, 30)))]
        fit = fit_burst(samples, fs, noise[0], noise[1], 8, get_preset("fast"), fixed_k=True)
        del clutter
        assert fit.accepted
        fits.add(fit.width.tobytes() + fit.amplitude.tobytes() + fit.centre.tobytes())
    return fits


def test_a_fit_does_not_depend_on_what_lies_in_the_heap():
    """Three paper-scene bursts (from a simulated recording) on which SciPy 1.17.1's MINPACK
    reads past its Jacobian (qrfac renorming the last pivot column): without the pad
    (fitter.MINPACK_PAD) each gave two different fits depending on the arrays around it; with
    it every fit is the same to the bit (docs/signal.md, "Fitter")."""
    data = np.load(DATA / "minpack_heap_bursts.npz")
    for i in range(3):
        fits = _fits_with_a_cluttered_heap(data[f"samples_{i}"], data[f"noise_{i}"], float(data["fs"]))
        assert len(fits) == 1, f"burst {i}: {len(fits)} different fits"


def test_the_minpack_pad_leaves_the_fit_as_it_was():
    """The pad is orthogonal to the problem: its parameter stays exactly 0, and a fit of the
    padded problem equals a fit of the bare one (where the bare one is not disturbed by the
    read past its Jacobian) to the bit."""
    from scipy import optimize

    fs = 1e5
    t = np.arange(300) / fs
    y = gaussians(t, 0.02, [0.5, 1.0, -0.2, 0.7], [8e-4, 1.3e-3, 1.7e-3, 2.2e-3], [2e-4, 3e-4, 1e-4, 2.5e-4])
    y = y + np.random.default_rng(7).normal(0.0, 0.01, t.size)
    u = np.arange(t.size, dtype=np.float64)
    problem = F._VarPro(u, y, np.sqrt(np.abs(y) + 0.05))
    x0 = np.array([75.0, 135.0, 165.0, 215.0] + [math.log(15.0)] * 4)
    bare = optimize.leastsq(problem.residual, x0, Dfun=problem.jacobian, ftol=1e-6, xtol=1e-6, gtol=0.0, maxfev=60)[0]
    padded = optimize.leastsq(
        problem.residual_padded, np.append(x0, 0.0), Dfun=problem.jacobian_padded, ftol=1e-6, xtol=1e-6,
        gtol=0.0, maxfev=60,
    )[0]
    assert padded[-1] == 0.0
    assert padded[:-1].tobytes() == bare.tobytes()
    assert not np.allclose(bare, x0)  # the fit moved: the comparison is of a real fit
