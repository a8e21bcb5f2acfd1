"""The detector chain: gain, offset, noise, shot noise, low-pass and ADC, each only when asked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from angvel.instrument.sim.detector import DetectorModel, LowPass


def test_default_detector_is_identity():
    det = DetectorModel()
    x = np.linspace(0, 5, 100)
    np.testing.assert_array_equal(det.apply(x, 1e5, None), x)


def test_gain_offset_and_white_noise():
    det = DetectorModel(gain=2.0, offset=0.5, noise_std=0.1)
    rng = np.random.default_rng(0)
    v = det.apply(np.ones(200_000), 1e5, rng)
    assert v.mean() == pytest.approx(2.5, abs=1e-3)
    assert v.std() == pytest.approx(0.1, rel=0.01)


def test_shot_noise_variance_is_mean_over_counts():
    det = DetectorModel(shot_counts_per_unit=50.0)
    v = det.apply(np.full(200_000, 4.0), 1e5, np.random.default_rng(1))
    assert v.mean() == pytest.approx(4.0, rel=2e-3)
    assert v.var() == pytest.approx(4.0 / 50.0, rel=0.02)


def test_adc_quantizes_and_counts_clipping():
    det = DetectorModel(adc_bits=4, adc_range=(0.0, 1.5))
    state = det.new_state(1e5)
    v = det.apply(np.array([-0.3, 0.0, 0.04, 0.06, 1.5, 2.0]), 1e5, None, state)
    lsb = 1.5 / 15
    np.testing.assert_allclose(v, [0.0, 0.0, 0.0, lsb, 1.5, 1.5])
    assert state.clipped == 2


@pytest.mark.parametrize("kind,order", [("single-pole", 1), ("butterworth", 5)])
def test_lowpass_is_3db_down_at_cutoff(kind, order):
    fs, fc = 100_000.0, 2_000.0
    det = DetectorModel(lowpass=LowPass(kind, fc, order))
    t = np.arange(200_000) / fs
    v = det.apply(np.sin(2 * np.pi * fc * t), fs, None)
    amp = np.sqrt(2) * v[100_000:].std()
    # the single pole is digitized by pole matching: within 3 % of 1/√2 at fc ≪ fs
    assert amp == pytest.approx(1 / math.sqrt(2), rel=0.03)


def test_lowpass_in_blocks_equals_lowpass_at_once():
    det = DetectorModel(offset=0.2, noise_std=0.05, lowpass=LowPass("butterworth", 5000.0, 4))
    x = np.random.default_rng(3).uniform(size=10_000)
    whole = det.apply(x, 1e5, np.random.default_rng(9))
    state = det.new_state(1e5)
    rng = np.random.default_rng(9)
    parts = [det.apply(x[a:b], 1e5, rng, state) for a, b in [(0, 1), (1, 777), (777, 4000), (4000, 10_000)]]
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-12)


def test_filter_starts_settled_on_the_offset():
    det = DetectorModel(offset=3.0, lowpass=LowPass("butterworth", 1000.0, 5))
    v = det.apply(np.zeros(100), 1e5, None)
    np.testing.assert_allclose(v, 3.0, atol=1e-9)
