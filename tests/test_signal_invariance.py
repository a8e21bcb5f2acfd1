"""Feature schema v3 (issue 11): regressor inputs that do not move with the nuisances.

One clean paper-scene transit (paper Fig. 2: R = 400 px, D = 340.3 px, φ = −0.178 rad,
Ω = 250 rad/s; peak SNR ≈ 450 at σ = 2 and ≈ 90 at σ = 10) is padded with baseline and run
through the detector and :func:`parameterize` with white noise σ = 0.5 … 10 added. The 30
noise draws per σ are 15 antithetic pairs (z, −z) from a seeded Generator, the same z at
every σ, and each draw gets random tails (``Burst.with_tails``, the paper's nuisance): in a
mean over the draws the part of a feature linear in the noise cancels, so what is left is
how far the noise moves the feature's mean. ``benchmarks/bench_invariance.py`` prints the
same comparison for every input of v2 and v3.

The v1/v2 reference vectors in tests/data/ were computed once, before schema v3 existed
(code at commit a77fe65), by this script (run from the checkout)::

    scene = load_scene("paper")
    clean = Simulator(scene.with_detector(noise_std=0.0)).transit(
        ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=250)).signal
    rng = np.random.default_rng(20261217)
    x = np.concatenate([np.zeros(3000), clean, np.zeros(3000)])
    x = x + rng.normal(0.0, 2.0, x.size)
    [b] = [b for b in detect_bursts(x, DetectorSettings.for_scene(scene)) if b.ok]
    np.save("tests/data/reference_burst.npy", np.concatenate(
        [[b.noise_level, b.noise_sigma, b.core_start - b.start, b.core_stop - b.start], b.samples]))
    for preset in ("fast", "balanced", "accurate"):
        fit = fit_burst(b.samples, scene.fs, b.noise_level, b.noise_sigma, 8, get_preset(preset))
        core = b.samples[b.core_start - b.start:b.core_stop - b.start] - b.noise_level
        for v in (1, 2):
            np.save(f"tests/data/reference_features_v{v}_{preset}.npy",
                    feature_vector(fit, FeatureSchema(8, v), core, scene.fs))

reference_burst.npy holds (noise level V, noise σ V, core start, core stop, samples V...),
so the test runs only the fitter and the feature code, not the simulator or the detector.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.analysis import analyze_burst, parameterize
from angvel.instrument.signal.detector import detect_bursts
from angvel.instrument.signal.features import (
    CORE_FRACTION,
    SHAPE_POINTS,
    FeatureSchema,
    burst_core,
    core_features,
    feature_vector,
)
from angvel.instrument.signal.fitter import fit_burst
from angvel.instrument.signal.presets import PRESETS, get_preset
from angvel.instrument.sim.trajectory import ArcTrajectory

DATA = Path(__file__).parent / "data"
FS = 1e5
PAD = 3000
SIGMAS = (0.5, 1.0, 2.0, 4.0, 6.0, 10.0)
DRAWS = 30
V2_SIGMAS = (2.0, 6.0, 10.0)
V3 = FeatureSchema(8, 3)
V4 = FeatureSchema(8, 4)
#: Inputs that depend on the noise by definition (the brief's exceptions).
NOISE_DEFINED = ("peak_snr", "r2", "max_error", "n_gaussians_first")
#: v3 inputs computed from the samples over the burst's own core (not from the Gaussians).
DATA_INPUTS = ("rect_time", "duration_10_90", "log_core_duration") + tuple(
    f"shape_{i}" for i in range(1, SHAPE_POINTS + 1))


@pytest.fixture(scope="module")
def clean(paper_sim):
    """The noise-free transit, padded with baseline on both sides (signal units)."""
    sig = paper_sim.transit(ArcTrajectory(R=400.0, D=340.3, phi=-0.178, omega=250.0)).signal
    return np.concatenate([np.zeros(PAD), sig, np.zeros(PAD)])


@pytest.fixture(scope="module")
def draws(clean):
    """(DRAWS, n) unit noise in antithetic pairs and one tail seed per draw."""
    rng = np.random.default_rng(20261211)
    z = rng.standard_normal((DRAWS // 2, clean.size))
    return np.concatenate([z, -z]), rng.integers(0, 2**32, DRAWS)


def _features(x, settings, schema, preset, tail_seed=None):
    bursts = [b for b in detect_bursts(x, settings) if b.ok]
    assert len(bursts) == 1, f"{len(bursts)} bursts detected in one transit"
    b = bursts[0]
    samples = b.samples if tail_seed is None else b.with_tails(np.random.default_rng(tail_seed))[2]
    return parameterize(samples, b, settings.fs, schema, preset)


@pytest.fixture(scope="module")
def noise_study(clean, draws, paper_detector_settings):
    """σ → (accepted v3 feature rows, v2 rows (σ in V2_SIGMAS only)), preset fast (the default model's)."""
    z, tails = draws
    preset = get_preset("fast")
    out = {}
    for sigma in SIGMAS:
        rows3, rows2 = [], []
        for zi, ts in zip(z, tails):
            x = clean + sigma * zi
            rows3.append(_features(x, paper_detector_settings, V3, preset, ts)[1])
            if sigma in V2_SIGMAS:
                rows2.append(_features(x, paper_detector_settings, FeatureSchema(8, 2), preset, ts)[1])
        out[sigma] = tuple(np.array([r for r in rows if r is not None]) for rows in (rows3, rows2))
    return out


def _shifts(study, index, names, which):
    """{name: [(σ, shift of the mean from σ = 2 in units of the σ = 2 std)]} for ``which``."""
    ref = study[2.0][index]
    sd = ref.std(axis=0, ddof=1)
    out = {}
    for j, name in enumerate(names):
        if name in which:
            out[name] = [(s, (study[s][index][:, j].mean() - ref[:, j].mean()) / sd[j])
                         for s in SIGMAS if len(study[s][index])]
    return out


def test_the_burst_is_clean_and_accepted_at_every_noise_level(noise_study):
    i_snr = V3.names.index("peak_snr")
    for sigma, (f3, _) in noise_study.items():
        assert len(f3) >= 0.9 * DRAWS, f"σ = {sigma}: only {len(f3)} of {DRAWS} draws accepted"
        assert f3[:, i_snr].min() >= 20.0
    # σ is what moves: peak SNR falls as 1/σ (the input meant to carry the noise level)
    snr = [noise_study[s][0][:, i_snr].mean() for s in SIGMAS]
    np.testing.assert_allclose(np.array(snr) * np.array(SIGMAS), snr[0] * SIGMAS[0], rtol=0.05)


def test_v3_data_inputs_do_not_move_with_the_noise(noise_study):
    bad = {n: [(s, round(v, 2)) for s, v in sh if not abs(v) < 1.0]
           for n, sh in _shifts(noise_study, 0, V3.names, DATA_INPUTS).items()}
    bad = {n: v for n, v in bad.items() if v}
    assert not bad, f"inputs whose mean moves by ≥ 1 std(σ = 2): {bad}"


def test_v3_fit_uses_all_2l_gaussians_at_every_noise_level(noise_study):
    """K = 2|l| whatever σ; fewer only where the added Gaussians keep degenerating and the
    fitter keeps its last sound fit (a rare event, not a noise rule)."""
    i_w = [V3.names.index(f"width_{i}") for i in range(1, 9)]
    for sigma, (f3, _) in noise_study.items():
        full = np.all(f3[:, i_w] > 0, axis=1)
        assert full.mean() >= 0.9, f"σ = {sigma}: only {full.sum()} of {len(f3)} fits with 2|l| Gaussians"


def test_v2_detector_core_moves_with_the_noise(noise_study):
    """The comparison sees what issue 11 is about: v2's core comes from the detector's k·σ
    threshold, so its duration (and its shape resampled over it) shrinks as σ grows."""
    shifts = dict(_shifts(noise_study, 1, FeatureSchema(8, 2).names, ("log_core_duration",))["log_core_duration"])
    assert shifts[10.0] < -1.0 and shifts[6.0] < -1.0


@pytest.mark.xfail(strict=True, reason="issue: the 2|l| Gaussians of Eq. 3 are not a unique parameterization "
                   "(paper Sec. 5); with a fixed K their slots still switch between local minima and a few "
                   "widths/amplitudes show outliers, at σ = 0.5 as well as at σ = 10")
def test_v3_gaussian_slots_do_not_move_with_the_noise(noise_study):
    slots = tuple(n for n in V3.names if n.split("_")[0] in ("amplitude", "centre", "width"))
    bad = {n: v for n, sh in _shifts(noise_study, 0, V3.names, slots).items()
           if (v := [(s, round(x, 2)) for s, x in sh if not abs(x) < 1.0])}
    assert not bad, f"slots whose mean moves by ≥ 1 std(σ = 2): {bad}"


def test_every_v4_input_but_the_noise_defined_ones_stays_put(noise_study):
    """Issue 11's criterion for the schema a model uses: from σ = 0.5 to 10 the mean of every
    input except peak SNR and the fit-quality inputs moves by less than its spread at σ = 2
    (v4 = v3 without the Gaussian slots, so its rows are the v3 rows' columns)."""
    cols = [V3.names.index(n) for n in V4.names]
    study = {s: (f3[:, cols], f2) for s, (f3, f2) in noise_study.items()}
    checked = tuple(n for n in V4.names if n not in NOISE_DEFINED)
    assert len(checked) == len(V4) - len(NOISE_DEFINED)
    bad = {n: v for n, sh in _shifts(study, 0, V4.names, checked).items()
           if (v := [(s, round(x, 2)) for s, x in sh if not abs(x) < 1.0])}
    assert not bad, f"v4 inputs whose mean moves by ≥ 1 std(σ = 2): {bad}"


@pytest.mark.parametrize("sigma", [0.0, 2.0, 10.0])
def test_v4_is_v3_without_the_gaussian_slots(sigma, clean, paper_detector_settings):
    x = clean + sigma * np.random.default_rng(9).standard_normal(clean.size)
    _, f3 = _features(x, paper_detector_settings, V3, get_preset("fast"))
    _, f4 = _features(x, paper_detector_settings, V4, get_preset("fast"))
    assert f3 is not None and f4 is not None
    assert len(f4) == len(V4) == 39 and not V4.has_slots and V4.fixed_k
    assert not any(n.split("_")[0] in ("amplitude", "centre", "width") for n in V4.names)
    np.testing.assert_array_equal(f4, f3[[V3.names.index(n) for n in V4.names]])


@pytest.mark.parametrize("schema", [V3, V4], ids=["v3", "v4"])
@pytest.mark.parametrize("preset", ["fast", "balanced"])
@pytest.mark.parametrize("sigma", [0.0, 2.0])
def test_v3_features_do_not_depend_on_gain_or_dc_offset(schema, preset, sigma, clean, paper_detector_settings):
    """One fixed trace (noise-free, or one fixed noise draw) times a gain plus an offset."""
    x = clean + sigma * np.random.default_rng(5).standard_normal(clean.size)
    ref = None
    for gain in (1.0, 0.1, 10.0):
        for offset in (0.0, -5.0, 1000.0):
            fit, f = _features(offset + gain * x, paper_detector_settings, schema, get_preset(preset))
            assert f is not None, fit.reason
            if ref is None:
                ref = f
            else:
                np.testing.assert_allclose(f, ref, rtol=1e-9, atol=0, err_msg=f"gain {gain}, offset {offset}")


@pytest.mark.parametrize("preset", ["fast", "balanced", "accurate"])
@pytest.mark.parametrize("version", [1, 2])
def test_v1_and_v2_features_are_unchanged(version, preset):
    inp = np.load(DATA / "reference_burst.npy")
    level, sigma, a, b = inp[:4]
    samples = inp[4:]
    fit = fit_burst(samples, FS, level, sigma, 8, get_preset(preset))
    got = feature_vector(fit, FeatureSchema(8, version), samples[int(a):int(b)] - level, FS)
    want = np.load(DATA / f"reference_features_v{version}_{preset}.npy")
    np.testing.assert_array_equal(got, want)


def test_schema_v3_names_units_and_id():
    assert len(V3) == len(V3.names) == 3 * 8 + 6 + SHAPE_POINTS + 1 == 63
    assert V3.id == "angvel.features.v3/8" and FeatureSchema.from_id(V3.id) == V3
    assert V3.fixed_k and not FeatureSchema(8, 2).fixed_k
    assert V3.names[-1] == "log_core_duration" and "centre_offset_1" in V3.names
    assert len(FeatureSchema(1, 3)) == 3 + 6 + SHAPE_POINTS + 1
    assert V4.id == "angvel.features.v4/8" and FeatureSchema.from_id(V4.id) == V4
    assert len(FeatureSchema(1, 4)) == 6 + SHAPE_POINTS + 1
    for bad in (0, 5):
        with pytest.raises(ParameterError, match="version"):
            FeatureSchema(8, bad)


def test_v3_core_on_a_known_pulse():
    """A Gaussian pulse 50·exp(−t²/s²) on a baseline of 7. Smoothed by a rect of w samples it
    is, to O(w⁴/s⁴), a Gaussian of variance s²/2 + w²/12 and peak 50·s/s′ (s′² = s² + w²/6), so
    its core at 10 % of that peak spans ±s′·√ln 10; the shape averages 1 and is symmetric, and
    rect_time = core area / G = s·√π·erf(√ln 10 · s′/s) · s′/s."""
    from math import erf, log, pi, sqrt

    s = 300.0  # samples
    t = np.arange(-2000, 2001, dtype=np.float64)
    y = 7.0 + 50.0 * np.exp(-((t / s) ** 2))
    core = burst_core(y, 7.0, FS)
    s2 = sqrt(s * s + core.smoothing**2 / 6.0)
    assert core.peak == pytest.approx(50.0 * s / s2, rel=1e-4)
    assert core.duration * FS == pytest.approx(2 * s2 * sqrt(log(1 / CORE_FRACTION)), abs=1.0)
    cf = core_features(y, 7.0, FS)
    assert cf["shape"].mean() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(cf["shape"], cf["shape"][::-1], rtol=1e-3)
    half = sqrt(log(1 / CORE_FRACTION)) * s2
    assert cf["rect_time"] * FS == pytest.approx(s * sqrt(pi) * erf(half / s) * s2 / s, rel=2e-3)


@pytest.mark.parametrize("fraction", [1e-3, 0.5, 0.999])
def test_v3_core_at_the_extremes_of_the_fraction(fraction):
    t = np.arange(-500, 501, dtype=np.float64)
    y = np.exp(-((t / 100.0) ** 2))
    core = burst_core(y, 0.0, FS, fraction)
    width = 2 * 100.0 * np.sqrt(np.log(1 / fraction))
    assert 0 <= core.start < core.stop <= (t.size - 1) / FS
    assert (core.stop - core.start) * FS == pytest.approx(width, abs=max(2.0, 0.02 * width))


def test_v3_bad_inputs_are_refused_with_a_reason(clean, paper_detector_settings):
    with pytest.raises(ParameterError, match="no positive peak"):
        burst_core(np.full(100, -1.0), 0.0, FS)
    with pytest.raises(ParameterError, match="no core"):
        burst_core(np.array([1.0, np.nan, 1.0]), 0.0, FS)
    [b] = [b for b in detect_bursts(clean, paper_detector_settings) if b.ok]
    fit = fit_burst(b.samples, FS, b.noise_level, b.noise_sigma, 8, get_preset("fast"), fixed_k=True)
    with pytest.raises(ParameterError, match="v3 needs"):
        feature_vector(fit, V3, b.core - b.noise_level, FS)


@pytest.mark.parametrize("preset", list(PRESETS))
def test_v3_through_analyze_burst_noise_free_and_with_reparameterizations(preset, clean, paper_detector_settings):
    [b] = [b for b in detect_bursts(clean, paper_detector_settings) if b.ok]
    res = analyze_burst(b, FS, V3, get_preset(preset))
    assert res.accepted and res.features.shape == (len(V3),) and np.all(np.isfinite(res.features))
    assert res.fit.n_gaussians == 8
    assert len(res.reparam_features) == get_preset(preset).n_reparam - 1
    i = V3.names.index("log_core_duration")
    for f in res.reparam_features:  # other tails, same core
        assert f[i] == pytest.approx(res.features[i], abs=1e-12)
