"""The Gaussian head's bounds on ln σ² (``log_variance_range``): the graph, torch and numpy use
one formula; the legacy (−6, 6) graph is built node for node as before; and a network whose
σ of ln Ω could not fall below e⁻³ ≈ 5 % over-covers the bursts it reads better than that,
which the range of today's models removes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.regress.onnx_graph import (
    LEGACY_LOG_VARIANCE_RANGE,
    LOG_VARIANCE_RANGE,
    FeatureTransform,
    MLPWeights,
    bounded_log_variance,
    build_onnx,
)
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.sim.scene import load_scene

SCHEMA = FeatureSchema(8, 4)
NAMES = SCHEMA.names


def test_the_bound_spans_its_range_and_is_the_identity_near_its_centre():
    for lo, hi in (LEGACY_LOG_VARIANCE_RANGE, LOG_VARIANCE_RANGE, (-1e-3, 1e-3)):
        c = 0.5 * (lo + hi)
        v = bounded_log_variance(np.array([-1e9, -1e3, 0.0, 1e3, 1e9]) + 0.0, (lo, hi))
        assert v[0] == pytest.approx(lo) and v[-1] == pytest.approx(hi)
        assert v[2] == pytest.approx(c)
        assert np.all(np.diff(v) >= 0)
        # slope 1 at the centre, so the head starts out unbounded in effect
        d = 1e-6 * (hi - lo)
        slope = (bounded_log_variance(np.array(d), (lo, hi)) - bounded_log_variance(np.array(-d), (lo, hi))) / (2 * d)
        assert slope == pytest.approx(1.0, rel=1e-6)
    # today's floor lies below the ≈ 1 % information bound of a burst; the legacy one above it
    assert math.exp(0.5 * LOG_VARIANCE_RANGE[0]) < 0.01 < math.exp(0.5 * LEGACY_LOG_VARIANCE_RANGE[0])
    for bad in ((1.0, 1.0), (2.0, -2.0)):
        with pytest.raises(ValueError, match="low < high"):
            bounded_log_variance(np.zeros(1), bad)


def _tiny_graph(rng, log_variance_range):
    tr = FeatureTransform(np.zeros(3, bool), np.ones(3), np.zeros(3), np.ones(3))
    layers = [(rng.normal(size=(3, 8)), rng.normal(size=8)), (rng.normal(size=(8, 3)), 4 * rng.normal(size=3))]
    return build_onnx(tr, [MLPWeights(layers)], "gaussian", 1.0, 1.0, 0.9,
                      log_variance_range=log_variance_range), layers


@pytest.mark.parametrize("log_variance_range", [LEGACY_LOG_VARIANCE_RANGE, LOG_VARIANCE_RANGE, (-20.0, -19.0)])
def test_the_graph_computes_the_bound_numpy_computes(log_variance_range):
    ort = pytest.importorskip("onnxruntime")
    rng = np.random.default_rng(3)
    model, layers = _tiny_graph(rng, log_variance_range)
    x = rng.normal(size=(64, 3)).astype(np.float32).astype(np.float64)
    h = np.maximum(x @ layers[0][0] + layers[0][1], 0) @ layers[1][0] + layers[1][1]
    want = 0.9 * np.exp(h[:, 0]) * np.exp(0.5 * bounded_log_variance(h[:, 1], log_variance_range))
    got = ort.InferenceSession(model.SerializeToString()).run(None, {"features": x.astype(np.float32)})[1]
    np.testing.assert_allclose(got, want, rtol=5e-4)  # a float32 graph (weights and sums) against float64
    names = {i.name for i in model.graph.initializer}
    # the legacy graph keeps its constants' names (the bundled models were saved with them)
    assert ({"inv_six", "six"} <= names) == (tuple(log_variance_range) == LEGACY_LOG_VARIANCE_RANGE)
    with pytest.raises(ValueError, match="low < high"):
        _tiny_graph(rng, (0.0, 0.0))


def two_precision_set(n: int, rng: np.random.Generator) -> TrainingSet:
    """Transits whose burst duration reads Ω to 1 % on half of them and to 12 % on the other half,
    a second feature saying which half (a clean run and a noisy one in one set)."""
    omega = np.exp(rng.uniform(math.log(50.0), math.log(1040.0), n))
    noisy = rng.random(n) < 0.5
    spread = np.where(noisy, 0.12, 0.01)
    x = np.ones((n, len(NAMES)))  # the other inputs say nothing
    duration = 0.5 / omega * np.exp(rng.normal(0, 1, n) * spread)
    for name in ("rect_time", "duration_10_90"):
        x[:, NAMES.index(name)] = duration
    x[:, NAMES.index("peak_snr")] = np.where(noisy, 10.0, 300.0)
    scene = load_scene("paper")
    return TrainingSet(
        features=x, omega=omega, R=rng.uniform(100, 920, n), D=rng.uniform(300, 700, n),
        phi=rng.uniform(0.4, 1.2, n), burst=np.arange(n), reparam=np.zeros(n, dtype=np.int64),
        core_samples=np.full(n, 500), status=[""] * n, schema=SCHEMA.id, spec={"seed": 3, "omega_max": 1040.0},
        scene_hash=scene.content_hash(), scene=scene.to_dict(), conditions=None,
    )


def _coverage_of_the_clean_half(ts: TrainingSet, log_variance_range, epochs: int = 50) -> tuple[float, float, dict]:
    pytest.importorskip("torch")
    import torch

    from angvel.instrument.regress.train import train_model

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a 32-unit network: one thread is faster than two
    try:
        res = train_model(ts, "default", seed=1, max_epochs=epochs, patience=epochs, members=1, hidden=32, batch=64,
                          lr_schedule="cosine", log_variance_range=log_variance_range)
    finally:
        torch.set_num_threads(threads)
    rng = np.random.default_rng(99)  # held-out transits of the same two halves
    test = two_precision_set(3000, rng)
    om, sd, _ = res.torch_predict(test.features)
    clean = test.features[:, NAMES.index("peak_snr")] > 100
    covered = np.abs(om - test.omega) <= sd
    return float(np.mean(covered[clean])), float(np.median(sd[clean] / om[clean])), res.card


@pytest.mark.slow
def test_a_clean_burst_gets_a_sigma_as_small_as_its_error_not_the_legacy_five_percent_floor():
    ts = two_precision_set(4000, np.random.default_rng(5))
    cov_new, rel_new, card = _coverage_of_the_clean_half(ts, LOG_VARIANCE_RANGE)
    assert card["log_variance_range"] == list(LOG_VARIANCE_RANGE)
    # the clean half is read to 0.7 % (median |error|): its σ_Ω comes down near that
    # (σ's head learns slowly; 50 epochs of 63 steps) and covers less than 90 %
    assert rel_new < 0.025
    assert cov_new < 0.9
    # (the floor shows after a few epochs already: 12 keep the suite short)
    cov_old, rel_old, card_old = _coverage_of_the_clean_half(ts, LEGACY_LOG_VARIANCE_RANGE, epochs=12)
    assert card_old["log_variance_range"] == list(LEGACY_LOG_VARIANCE_RANGE)
    # the legacy floor: σ of ln Ω ≥ 5 % before the one calibration factor, which is fitted over
    # both halves, so the clean half's σ_Ω is several times its error and covers it all
    assert rel_old > 0.04
    assert cov_old > 0.97


def test_training_refuses_an_empty_log_variance_range():
    pytest.importorskip("torch")
    from angvel.instrument.regress.train import train_model

    ts = two_precision_set(50, np.random.default_rng(1))
    with pytest.raises(DatasetError, match="log-variance-range"):
        train_model(ts, "default", max_epochs=1, log_variance_range=(3.0, -11.0))
