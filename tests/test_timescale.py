"""The time-scale similarity of a transit: the paper scene at 1 MS/s is the paper scene at
100 kS/s sample for sample, and a model rescaled in time (``angvel model timescale``) gives
10 × the source's Ω on the same transits (instrument/regress/timescale.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from angvel.instrument.cli import main
from angvel.instrument.errors import ParameterError, SceneError
from angvel.instrument.regress.errors import ModelMismatchError
from angvel.instrument.regress.runtime import OmegaModel, bundled_model_path
from angvel.instrument.regress.timescale import time_kinds, time_scaled_model
from angvel.instrument.signal.analysis import analyze_signal
from angvel.instrument.signal.detector import DetectorSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream


def test_the_1ms_scene_is_the_paper_scene_ten_times_faster():
    paper, fast = load_scene("paper"), load_scene("paper-1ms")
    assert fast.content_hash() == paper.time_scaled(10.0).content_hash()
    assert fast.fs == 1e6 and fast.training.omega == (500.0, 10400.0) and fast.flow.rate_hz == 200.0
    a = FlowStream(paper, np.random.default_rng(3))
    b = FlowStream(fast, np.random.default_rng(3))
    x, y = a.read(400_000), b.read(400_000)
    assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(x))  # sample for sample
    assert len(a.truth) == len(b.truth) >= 20
    for ta, tb in zip(a.truth, b.truth):
        assert ta.start == tb.start and tb.omega == pytest.approx(10.0 * ta.omega, rel=1e-12)


def test_time_scaling_is_refused_where_it_is_not_exact():
    with pytest.raises(SceneError, match="nuisance"):
        load_scene("paper-lab").time_scaled(10.0)
    for bad in (0.0, -2.0, float("inf"), float("nan"), True):
        with pytest.raises(ParameterError, match="factor"):
            load_scene("paper").time_scaled(bad)
    # the extremes of the factor: the similarity holds at any rate
    for f in (1e-3, 1e3):
        s = load_scene("paper").time_scaled(f)
        assert s.fs == pytest.approx(1e5 * f) and s.training.omega[1] == pytest.approx(1040.0 * f)


def test_the_detector_of_the_twin_is_the_same_in_samples():
    a = DetectorSettings.for_scene(load_scene("paper"))
    b = DetectorSettings.for_scene(load_scene("paper-1ms"))
    assert (a.w_long, a.w_short, a.min_samples, a.split_table) == (b.w_long, b.w_short, b.min_samples, b.split_table)
    assert a.noise_tau_s * a.fs == pytest.approx(b.noise_tau_s * b.fs) and a.noise_tau_s == pytest.approx(0.5)


def test_time_kinds_follow_the_schema_units():
    kinds = time_kinds(FeatureSchema(8, 2))
    names = FeatureSchema(8, 2).names
    assert kinds[names.index("rect_time")] == "s" and kinds[names.index("width_3")] == "s"
    assert kinds[names.index("centre_offset_2")] == "s" and kinds[names.index("log_core_duration")] == "ln s"
    assert kinds[names.index("peak_snr")] == "" and kinds[names.index("shape_7")] == ""


def _estimates(scene_name: str, model_name: str, seed: int):
    scene = load_scene(scene_name)
    settings = DetectorSettings.for_scene(scene)  # the same in samples at both rates
    model = OmegaModel(bundled_model_path(model_name))
    schema = FeatureSchema.from_id(model.card["schema"])
    stream = FlowStream(scene, np.random.default_rng(seed), n_transits=25)
    results = [r for r in analyze_signal(stream.read_to_end(), settings, schema,
                                         get_preset("fast")) if r.features is not None]
    est = model.estimate([np.vstack([r.features, *r.reparam_features]) for r in results])
    return results, est


@pytest.mark.slow
def test_the_1ms_model_gives_ten_times_paper_ideal_on_the_same_transits():
    """End to end: the same 25 transits, simulated, detected, fitted and estimated at 100 kS/s
    with ``paper-ideal`` and at 1 MS/s with ``paper-1ms`` — the bursts are the same and every
    estimate is 10 × (to float32 rounding), with the same flags."""
    slow, est_slow = _estimates("paper", "paper-ideal", 17)
    fast, est_fast = _estimates("paper-1ms", "paper-1ms", 17)
    assert [r.burst.key() for r in slow] == [r.burst.key() for r in fast] and len(slow) >= 20
    for a, b in zip(est_slow, est_fast):
        assert b.omega == pytest.approx(10.0 * a.omega, rel=1e-4)
        assert b.omega_std == pytest.approx(10.0 * a.omega_std, rel=2e-2)
        assert b.R == pytest.approx(a.R, rel=2e-3)
        assert b.flags == a.flags


def test_model_timescale_writes_a_checked_model(tmp_path, capsys):
    out = tmp_path / "fast.onnx"
    assert main(["model", "timescale", "--model", "paper-ideal", "--scene", "paper-1ms", "--out", str(out)]) == 0
    assert "× 10 in time" in capsys.readouterr().out
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["derived_from"]["name"] == "paper-ideal" and card["derived_from"]["time_scale"] == 10.0
    assert card["training_ranges"]["omega"] == [500.0, 10400.0] and "metrics" not in card
    model = OmegaModel(out)
    assert model.check_scene(load_scene("paper-1ms")).inside
    with pytest.raises(ModelMismatchError):
        model.check_scene(load_scene("paper"))  # fs is a fixed part of a model's scene
    # the output exists now: refused, nothing overwritten
    assert main(["model", "timescale", "--model", "paper-ideal", "--scene", "paper-1ms", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_model_timescale_refuses_what_has_no_exact_rescaling(tmp_path):
    with pytest.raises(ModelMismatchError, match="not model"):
        time_scaled_model(bundled_model_path("paper-ideal"), load_scene("solid-body"), tmp_path / "a.onnx")
    with pytest.raises(ModelMismatchError, match="cannot be time-scaled"):  # paper-lab has nuisances
        time_scaled_model(bundled_model_path("default"), load_scene("paper-1ms"), tmp_path / "b.onnx")
    with pytest.raises(ParameterError, match="head"):  # the paper's MSE network with its σ table
        time_scaled_model(bundled_model_path("paper-mlp"), load_scene("paper-1ms"), tmp_path / "c.onnx")
    assert not list(tmp_path.iterdir())
