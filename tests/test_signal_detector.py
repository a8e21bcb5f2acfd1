"""Burst detection (paper Sec. 4.1.1) against simulated streams with ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from angvel.instrument.errors import AngvelError, ParameterError
from angvel.instrument.signal import detector as D
from angvel.instrument.signal.detector import BurstDetector, DetectorSettings, detect_bursts
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.stream import FlowStream
from angvel.instrument.sim.trajectory import ArcTrajectory
from signal_helpers import score_detections


def stream(scene, seed, n=300, noise=None, snr=None, rate=None):
    if snr is not None:
        quiet = FlowStream(scene.with_detector(noise_std=0.0), np.random.default_rng(seed), n_transits=n, rate_hz=rate)
        quiet.read_to_end()
        noise = min(t.peak for t in quiet.truth) / snr  # the weakest transit has this peak SNR
    s = FlowStream(scene.with_detector(noise_std=noise), np.random.default_rng(seed), n_transits=n, rate_hz=rate)
    return s.read_to_end(), s.truth


@pytest.mark.parametrize("seed", [1, 2])
def test_paper_noise_recall_and_no_split_or_merge(paper_scene, paper_detector_settings, seed):
    x, truth = stream(paper_scene, seed, noise=2.0)
    om = np.array([abs(t.omega) for t in truth])
    assert om.min() < 150 and om.max() > 900  # Ω spans the training range
    score = score_detections(truth, detect_bursts(x, paper_detector_settings))
    assert score.recall >= 0.99
    assert (score.split, score.merged, score.spurious) == (0, 0, 0)


@pytest.mark.parametrize("seed", [1, 2])
def test_snr5_recall_and_no_split_or_merge(paper_scene, paper_detector_settings, seed):
    """The weakest transit of the stream has a peak SNR of 5."""
    x, truth = stream(paper_scene, seed, snr=5.0)
    score = score_detections(truth, detect_bursts(x, paper_detector_settings))
    assert score.recall >= 0.99
    assert (score.split, score.merged, score.spurious) == (0, 0, 0)


@pytest.mark.parametrize("level", ["paper", "snr5"])
def test_dense_flow_of_100_per_second(paper_scene, paper_detector_settings, level):
    """Transits closer than the long rect share a cluster and must be split correctly."""
    kw = {"noise": 2.0} if level == "paper" else {"snr": 5.0}
    x, truth = stream(paper_scene, 3, n=200, rate=100.0, **kw)
    score = score_detections(truth, detect_bursts(x, paper_detector_settings))
    assert score.recall >= 0.99
    assert (score.split, score.merged, score.spurious) == (0, 0, 0)


def test_noise_free_stream_finds_every_transit(quiet_paper_scene, paper_detector_settings):
    x, truth = stream(quiet_paper_scene, 3, n=100, noise=0.0)
    bursts = detect_bursts(x, paper_detector_settings)
    score = score_detections(truth, bursts)
    assert (score.missed, score.split, score.merged, score.spurious) == (0, 0, 0, 0)
    for b in bursts:
        assert b.noise_sigma == 0.0 and np.all(np.isfinite(b.samples))


def test_dc_drift_and_gain_change_do_not_blind_the_detector(paper_scene, paper_detector_settings):
    x, truth = stream(paper_scene, 4, n=200, noise=2.0)
    t = np.arange(x.size) / paper_scene.fs
    drifted = x + 40.0 * t / t[-1]  # a 40 V (20 σ) baseline drift
    half = x.size // 2
    drifted[half:] *= 3.0  # and the gain triples halfway
    bursts = detect_bursts(drifted, paper_detector_settings)
    score = score_detections(truth, bursts)
    assert score.recall >= 0.99 and score.spurious == 0


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_streaming_equals_batch_for_any_chunking(paper_scene, paper_detector_settings, data):
    x, _ = _short_stream(paper_scene)
    ref = detect_bursts(x, paper_detector_settings)
    sizes = data.draw(st.lists(st.integers(min_value=1, max_value=30_000), min_size=1, max_size=60))
    det = BurstDetector(paper_detector_settings)
    got, pos, k = [], 0, 0
    while pos < x.size:
        n = sizes[k % len(sizes)]
        got += det.push(x[pos : pos + n])
        pos += n
        k += 1
    got += det.finish()
    assert [b.key() for b in got] == [b.key() for b in ref]
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.context, b.context)


_CACHE: dict = {}


def _short_stream(scene):
    if "x" not in _CACHE:
        x, truth = stream(scene, 11, n=60, noise=2.0, rate=100.0)
        x = x.copy()
        x[40_000:40_005] = np.nan  # a non-finite stretch, reported and skipped
        _CACHE["x"] = (x, truth)
    return _CACHE["x"]


def test_single_sample_chunks_equal_batch(paper_scene, paper_detector_settings):
    x, _ = _short_stream(paper_scene)
    x = x[:60_000]
    ref = detect_bursts(x, paper_detector_settings)
    det = BurstDetector(paper_detector_settings)
    got = []
    for v in x:
        got += det.push(np.array([v]))
    got += det.finish()
    assert [b.key() for b in got] == [b.key() for b in ref]


def test_non_finite_samples_are_flagged_and_detection_continues(paper_scene, paper_detector_settings):
    x, truth = stream(paper_scene, 5, n=40, noise=2.0)
    t0 = truth[10]
    x = x.copy()
    mid = (t0.start + t0.stop) // 2
    x[mid : mid + 3] = np.nan  # inside a burst
    gap = (truth[20].stop + truth[21].start) // 2
    x[gap : gap + 50] = np.inf  # between bursts
    bursts = detect_bursts(x, paper_detector_settings)
    nonfinite = [b for b in bursts if b.reason == D.REASON_NONFINITE]
    assert any(b.core_start <= mid < b.core_stop for b in nonfinite)
    assert any(b.core_start <= gap < b.core_stop for b in nonfinite)
    ok = [b for b in bursts if b.ok]
    assert all(np.all(np.isfinite(b.samples)) for b in ok)
    score = score_detections(truth, bursts)
    assert score.missed == 0  # transits after the bad samples are still found


def test_burst_running_into_the_end_and_starting_before_the_data(paper_scene, paper_detector_settings):
    x, truth = stream(paper_scene, 6, n=20, noise=2.0)
    t = truth[5]
    cut = t.start + (t.stop - t.start) // 2
    end_bursts = detect_bursts(x[:cut], paper_detector_settings)
    assert end_bursts[-1].reason == D.REASON_END
    start_bursts = detect_bursts(x[cut:], paper_detector_settings)
    assert start_bursts[0].reason == D.REASON_START


def test_too_short_burst_is_reported(paper_detector_settings):
    # a flash a few samples long, as a particle far too fast for fs gives
    t = np.arange(12_000, dtype=float)
    x = 300.0 * np.exp(-(((t - 6000.0) / 0.7) ** 2)) + np.random.default_rng(0).normal(0, 2.0, t.size)
    bursts = detect_bursts(x, paper_detector_settings)
    assert len(bursts) == 1 and bursts[0].reason == D.REASON_SHORT
    assert bursts[0].core_stop - bursts[0].core_start < paper_detector_settings.min_samples


def test_two_particles_at_once_are_an_overlap(quiet_paper_scene, paper_detector_settings):
    from dataclasses import replace

    from angvel.instrument.sim.beams import PetalBeam

    # petals rotated so that the one revolution of a concentric orbit starts in a null
    sim = Simulator(replace(quiet_paper_scene, beam=PetalBeam(4, 0, 93.84, phase=math.pi)))
    ring = quiet_paper_scene.beam.ring_radius
    one = sim.transit(ArcTrajectory(R=ring, D=0.0, phi=0.0, omega=400.0), noise=False).signal
    # a second particle on a concentric orbit 2.5x faster, entering at the same time
    other = sim.transit(ArcTrajectory(R=ring * 1.1, D=0.0, phi=0.0, omega=1000.0), noise=False).signal
    both = one.copy()
    both[: other.size] += other
    pad = np.zeros(4000)
    rng = np.random.default_rng(1)
    single = np.concatenate([pad, one, pad]) + rng.normal(0, 2.0, one.size + 8000)
    double = np.concatenate([pad, both, pad]) + rng.normal(0, 2.0, both.size + 8000)
    assert both.size == one.size
    assert [b.reason for b in detect_bursts(single, paper_detector_settings)] == [""]
    assert [b.reason for b in detect_bursts(double, paper_detector_settings)] == [D.REASON_OVERLAP]


@pytest.mark.parametrize(
    "x",
    [np.empty(0), np.array([3.0]), np.full(10_000, 7.5), np.full(5000, np.nan), np.zeros(100_000)],
    ids=["empty", "single", "constant", "all-nan", "zeros"],
)
def test_degenerate_inputs(paper_detector_settings, x):
    bursts = detect_bursts(x, paper_detector_settings)
    if np.isnan(x).any():
        assert len(bursts) == 1 and bursts[0].reason == D.REASON_NONFINITE
    else:
        assert bursts == []


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_amplitude_scale_and_float32_do_not_change_detections(paper_scene, paper_detector_settings, scale):
    x, _ = stream(paper_scene, 7, n=30, noise=2.0)
    ref = [b.key() for b in detect_bursts(x, paper_detector_settings)]
    assert [b.key() for b in detect_bursts(x * scale, paper_detector_settings)] == ref
    f32 = detect_bursts(x.astype(np.float32), paper_detector_settings)
    assert len(f32) == len(ref)


def test_bad_input_is_refused(paper_scene, paper_detector_settings):
    with pytest.raises(ParameterError, match="1-D"):
        detect_bursts(np.zeros((10, 10)), paper_detector_settings)
    with pytest.raises(ParameterError, match="fs"):
        DetectorSettings(fs=-1.0, rect_long_s=1e-3, rect_short_s=1e-4)
    with pytest.raises(ParameterError, match="rect_short_s"):
        DetectorSettings(fs=1e5, rect_long_s=1e-4, rect_short_s=1e-3)
    det = BurstDetector(paper_detector_settings)
    det.finish()
    with pytest.raises(ParameterError, match="finish"):
        det.push(np.zeros(3))


def test_memory_stays_bounded_on_a_long_stream(paper_scene, paper_detector_settings):
    s = FlowStream(paper_scene, np.random.default_rng(9), rate_hz=100.0)
    det = BurstDetector(paper_detector_settings)
    n = 0
    for _ in range(60):  # 6 s of signal in 10 000-sample blocks
        n += len(det.push(s.read(10_000)))
        assert det._buf.size < 60_000
    assert n > 300


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=3000),
    st.sampled_from([1.0, 1e-6, 1e6]),
)
def test_fuzz_detector_raises_only_project_errors(paper_detector_settings, values, scale):
    with np.errstate(over="ignore", invalid="ignore"):  # the scaling itself may overflow to inf
        x = np.array(values, dtype=np.float64) * scale if values else np.empty(0)
    try:
        with np.errstate(all="ignore"):
            bursts = detect_bursts(x, paper_detector_settings)
    except AngvelError:
        return
    for b in bursts:
        assert b.start <= b.core_start <= b.core_stop <= b.stop
        assert b.ok is (b.reason == "")
        if b.ok:
            assert np.all(np.isfinite(b.samples))


def test_bursts_that_reach_the_daq_range_are_rejected_as_saturated(paper_scene, paper_detector_settings):
    """A bright flow through a ±range DAQ: the clipped bursts are rejected (never fitted as if
    their flat tops were the particle's), the others are untouched."""
    from dataclasses import replace

    x, truth = stream(paper_scene, 21, n=40, noise=2.0)
    peak = np.array([t.peak for t in truth])
    range_v = float(np.median(peak))  # about half the bursts reach it
    clipped = np.clip(x, -range_v, range_v)
    sat = replace(paper_detector_settings, saturation_v=range_v)
    bursts = detect_bursts(clipped, sat)
    plain = detect_bursts(x, paper_detector_settings)
    assert len(bursts) == len(plain)
    saturated = [b for b in bursts if b.reason == D.REASON_SATURATED]
    reaching = [b for b in plain if np.max(np.abs(x[b.start:b.stop])) >= range_v * (1 - D.SATURATION_MARGIN)]
    assert len(saturated) == len(reaching) >= 10
    assert all(not b.ok for b in saturated)
    # without a known range nothing is rejected for it (and unclipped bursts are the same either way)
    assert not [b for b in detect_bursts(clipped, paper_detector_settings) if b.reason == D.REASON_SATURATED]
    kept = {(b.start, b.stop) for b in bursts if b.reason != D.REASON_SATURATED}
    assert kept == {(b.start, b.stop) for b in plain if b not in reaching}


def test_saturation_level_must_be_positive(paper_detector_settings):
    from dataclasses import replace

    with pytest.raises(ParameterError, match="saturation_v"):
        replace(paper_detector_settings, saturation_v=0.0)


def test_samples_to_frame_counts_what_completes_the_current_frame(paper_detector_settings):
    from angvel.instrument.signal.detector import BurstDetector

    det = BurstDetector(paper_detector_settings)
    f = paper_detector_settings.frame
    assert det.samples_to_frame == f
    det.push(np.zeros(f - 10))
    assert det.samples_to_frame == 10
    det.push(np.zeros(10))
    assert det.samples_to_frame == f
    det.push(np.zeros(3 * f + 7))
    assert det.samples_to_frame == f - 7


def test_the_pilot_of_a_scene_is_measured_once_and_gives_what_measuring_it_again_gives(paper_scene):
    """for_scene keeps the pilot's parameters per pilot scene: asking again (another tail seed,
    the same scene with other noise) gives the very parameters a fresh pilot measures; another
    rate or another beam is another pilot."""
    from dataclasses import replace

    first = DetectorSettings.for_scene(paper_scene, tail_seed=5)
    pilot = paper_scene.with_detector(noise_std=0.0)
    assert D._pilot_key(pilot) in D._PILOTS
    again = DetectorSettings.for_scene(paper_scene.with_detector(noise_std=3.0 * paper_scene.detector.noise_std))
    fresh = D._pilot_parameters(pilot)  # measured anew, not from the cache
    assert vars(first) == {**vars(again), "tail_seed": 5} == {**vars(DetectorSettings(**fresh)), "tail_seed": 5}
    slower = DetectorSettings.for_scene(paper_scene, fs=paper_scene.fs / 2)
    assert slower.fs == paper_scene.fs / 2 and slower.max_duration_s != first.max_duration_s  # measured at its rate
    assert D._pilot_key(replace(pilot, beam=replace(pilot.beam, l=3))) != D._pilot_key(pilot)



def test_the_pilot_memo_keeps_the_scenes_asked_for_last(paper_scene, monkeypatch):
    """The memo of pilots stays bounded: past MAX_PILOTS scenes the least recently asked is
    dropped, and measured again when it is asked for."""
    import collections

    real = D._pilot_parameters(paper_scene.with_detector(noise_std=0.0))
    measured = []

    def pilot(scene):
        measured.append(scene.fs)
        return {**real, "fs": scene.fs}

    monkeypatch.setattr(D, "_PILOTS", collections.OrderedDict())
    monkeypatch.setattr(D, "MAX_PILOTS", 2)
    monkeypatch.setattr(D, "_pilot_parameters", pilot)
    fs = paper_scene.fs
    for rate in (fs, fs / 2, fs, fs / 4):  # fs asked again before fs/4 arrives: fs/2 is dropped
        assert DetectorSettings.for_scene(paper_scene, fs=rate).fs == rate
    assert measured == [fs, fs / 2, fs / 4] and len(D._PILOTS) == 2
    DetectorSettings.for_scene(paper_scene, fs=fs)  # kept
    DetectorSettings.for_scene(paper_scene, fs=fs / 2)  # dropped: measured again
    assert measured == [fs, fs / 2, fs / 4, fs / 2] and len(D._PILOTS) == 2
