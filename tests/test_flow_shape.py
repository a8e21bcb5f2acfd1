"""The run check's comparison of a run's burst shapes with its stated flow's, simulated
(``runcheck.FlowShape``, ``RunCheck.shape_z``): bursts of the simulated flow's shape pass over
thousands of looks, a shift of 0.6 of one input's spread is caught by name, the window's
running sums stay exact, and a flow point keeps its shape through the JSON cache."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.flowcal import FlowPoint
from angvel.instrument.regress.runcheck import (
    SHAPE_MIN_BURSTS,
    WINDOW,
    BurstSummary,
    FlowShape,
    ModelExpectation,
    RunCheck,
    burst_summary,
    shape_columns,
)

NAMES = ["peak_snr", "duration_10_90"] + [f"shape_{i}" for i in range(1, 9)]
MEAN = np.linspace(0.1, 0.9, 8)
SD = np.full(8, 0.2)


def simulated(n: int, rng: np.random.Generator) -> FlowShape:
    x = np.hstack([np.full((n, 2), 1.0), MEAN + SD * rng.standard_normal((n, 8))])
    shape = FlowShape.of(x, NAMES)
    assert shape is not None
    return shape


def bursts(n: int, rng: np.random.Generator, shift: np.ndarray | float = 0.0) -> list[BurstSummary]:
    rows = MEAN + shift + SD * rng.standard_normal((n, 8))
    return [BurstSummary(noise_sigma=2.0, peak_snr=100.0, duration=3e-3, n_samples=200, shape=tuple(r)) for r in rows]


def expectation(shape: FlowShape | None) -> ModelExpectation:
    card = ModelExpectation(model="m", noise_std=None, peak_snr=None, duration=None, n_samples=None)
    return card.for_flow(0.1, 1000, "solid-body", shape)


def warnings(check: RunCheck, source: list[BurstSummary]) -> list[str]:
    return [w for w in (check.add(b) for b in source) if w]


def test_a_flow_shape_is_the_mean_and_variance_of_the_shape_inputs():
    rng = np.random.default_rng(1)
    s = simulated(300, rng)
    assert s.names == tuple(NAMES[2:]) and s.n == 300 and shape_columns(NAMES) == list(range(2, 10))
    np.testing.assert_allclose(s.mean, MEAN, atol=0.05)
    np.testing.assert_allclose(np.sqrt(s.var), SD, rtol=0.15)
    assert FlowShape.of(np.ones((5, 2)), ["peak_snr", "r2"]) is None  # a schema without shape inputs
    assert FlowShape.of(np.ones((1, 10)), NAMES) is None
    with pytest.raises(ParameterError, match="one mean and one variance"):
        FlowShape(("shape_1",), (0.1, 0.2), (0.1,), 10)
    with pytest.raises(ParameterError, match="at least 2"):
        FlowShape(("shape_1",), (0.1,), (0.1,), 1)
    with pytest.raises(ParameterError, match="negative"):
        FlowShape(("shape_1",), (0.1,), (-0.1,), 10)
    with pytest.raises(ParameterError, match="non-finite"):
        FlowShape(("shape_1",), (float("nan"),), (0.1,), 10)


def test_bursts_shaped_as_the_simulated_flow_are_not_warned_about_over_thousands_of_looks():
    for seed in range(4):
        rng = np.random.default_rng(seed)
        check = RunCheck(expectation(simulated(300, rng)))
        assert warnings(check, bursts(3000, rng)) == []
        z = check.shape_z()
        assert z is not None and np.max(np.abs(z)) < 4.5


def test_a_shift_of_six_tenths_of_one_inputs_spread_is_caught_and_named():
    rng = np.random.default_rng(7)
    check = RunCheck(expectation(simulated(300, rng)))
    shift = np.zeros(8)
    # the l = 3 beam on a solid-body flow: 0.9 of the spread; 500 bursts against 300 simulated
    # see 6 standard errors at 0.44 of it
    shift[5] = 0.6 * SD[5]
    (w,) = warnings(check, bursts(WINDOW, rng, shift))
    assert "not shaped as the stated flow's" in w and "shape_6" in w and "300 simulated" in w
    # before SHAPE_MIN_BURSTS the window's mean is not judged, however far off
    early = RunCheck(expectation(simulated(300, rng)))
    assert warnings(early, bursts(SHAPE_MIN_BURSTS - 1, rng, 5 * SD)) == []
    assert early.shape_z() is None
    assert warnings(early, bursts(1, rng, 5 * SD))  # the 100th burst


def test_without_a_stated_flows_shape_the_shapes_are_not_compared():
    rng = np.random.default_rng(3)
    check = RunCheck(expectation(None))
    assert warnings(check, bursts(600, rng, 5 * SD)) == [] and check.shape_z() is None
    # nor are bursts without a shape counted against a flow's
    check = RunCheck(expectation(simulated(300, rng)))
    plain = [BurstSummary(noise_sigma=2.0, peak_snr=100.0, duration=3e-3, n_samples=200) for _ in range(600)]
    assert warnings(check, plain) == [] and check.shape_z() is None


def test_the_windows_running_sums_equal_the_window_after_it_has_turned_over():
    rng = np.random.default_rng(11)
    check = RunCheck(expectation(simulated(300, rng)), window=200)
    source = bursts(1234, rng)
    warnings(check, source)
    rows = np.array([b.shape for b in source[-200:]])
    n = len(rows)
    mean, var = rows.mean(axis=0), rows.var(axis=0, ddof=1)
    fs = check.expect.flow_shape
    want = (mean - np.array(fs.mean)) / np.sqrt(var / n + np.array(fs.var) / fs.n)
    np.testing.assert_allclose(check.shape_z(), want, rtol=1e-9)


def test_a_burst_summary_carries_the_shape_inputs_the_flow_compares():
    class Burst:
        noise_sigma, core_start, core_stop = 2.0, 0, 200

    class Result:
        burst = Burst()
        features = np.arange(10, dtype=np.float64)

    rng = np.random.default_rng(2)
    b = burst_summary(Result(), NAMES, False, expect=expectation(simulated(50, rng)))
    np.testing.assert_array_equal(b.shape, np.arange(2, 10, dtype=np.float64))
    assert burst_summary(Result(), NAMES, False, expect=expectation(None)).shape is None


def test_a_flow_point_keeps_its_shape_through_its_json_cache():
    rng = np.random.default_rng(5)
    s = simulated(40, rng)
    p = FlowPoint(omega=400.0, n_transits=50, n_estimates=40, n=35, mean=401.0, std=30.0, uncertain=3,
                  shape_names=s.names, shape_mean=s.mean, shape_var=s.var, shape_n=s.n)
    back = FlowPoint(**json.loads(json.dumps(asdict(p))))
    assert back == p and back.shape == s
    assert p.to_json()["shape_bursts"] == 40
    assert FlowPoint(omega=400.0, n_transits=50, n_estimates=40, n=35, mean=401.0, std=30.0, uncertain=3).shape is None
