"""The Ω regressor on the live path: the bundled models behind the live predictor contract,
estimates against the simulated truth, refusal of a model for another scene or preset,
flags as bits and names, and ``angvel analyze RECORDING.h5`` giving the live results."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.bus import FullPolicy
from angvel.instrument.acquire.errors import RigConfigError, SessionError
from angvel.instrument.acquire.measure import ResultDigest, score_against_truth
from angvel.instrument.acquire.model import MODEL_NAMES, ModelPredictor, check_model_spec, load_predictor
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.recording import open_recording
from angvel.instrument.acquire.results import FLAG_BITS, LiveResult, flag_bits, flag_names
from angvel.instrument.acquire.rig import load_rig, virtual_bench
from angvel.instrument.acquire.session import LiveSession
from angvel.instrument.acquire.worker import ProcessingSettings
from angvel.instrument.cli import main as angvel
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.runtime import FLAG_R_CRITICAL, FLAG_SNR, OmegaModel, bundled_model_path
from angvel.instrument.signal.analysis import analyze_signal
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

ROOT = Path(__file__).resolve().parents[1]

#: The bundled default model's feature schema (read from its card, so a retrained default keeps the tests).
DEFAULT_SCHEMA = json.loads(bundled_model_path("default").with_suffix(".json").read_text())["schema"]


def run(session: LiveSession) -> list[LiveResult]:
    sub = session.subscribe("test", 1 << 14, FullPolicy.BLOCK)
    session.start()
    try:
        assert session.wait(90.0), "the run did not reach max_samples in time"
    finally:
        assert session.stop(10.0)
    return [m for m in sub.drain() if isinstance(m, LiveResult)]


def test_flags_round_trip_between_names_and_bits():
    names = [FLAG_R_CRITICAL, FLAG_SNR]
    bits = flag_bits(names)
    assert bits == FLAG_BITS[FLAG_R_CRITICAL] | FLAG_BITS[FLAG_SNR]
    assert flag_names(bits) == names and flag_names(0) == []
    assert flag_names(1 << 12) == ["bit 12"]
    with pytest.raises(ParameterError, match="unknown estimate flag 'wobbly'"):
        flag_bits(["wobbly"])


def test_model_specs_are_names_or_existing_onnx_files(tmp_path):
    assert MODEL_NAMES == ("none", "default", "paper-ideal", "paper-mlp", "solid-body", "paper-1ms")
    assert check_model_spec("paper-mlp") == "paper-mlp"
    path = str(bundled_model_path("default"))
    assert check_model_spec(path) == path
    with pytest.raises(ParameterError, match=r"unknown model 'big\.onnx'; available: none, default, paper-ideal, paper-mlp"):
        check_model_spec("big.onnx", tmp_path)
    assert load_predictor("none") is None
    # a rig names a model file relative to itself
    model = tmp_path / "m.onnx"
    model.write_bytes(bundled_model_path("default").read_bytes())
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text('[analysis]\nmodel = "m.onnx"\n')
    assert load_rig(rig_file).analysis.model == str(model)
    rig_file.write_text('[analysis]\nmodel = "gone.onnx"\n')
    with pytest.raises(RigConfigError, match="analysis.model: unknown model 'gone.onnx'"):
        load_rig(rig_file)


def test_the_adapter_matches_the_model_and_averages_parameterizations(paper_detector_settings):
    model = OmegaModel(bundled_model_path("default"))
    pred = ModelPredictor(model)
    assert pred.schema_id == DEFAULT_SCHEMA and pred.trained_preset == "fast"
    scene = load_scene("paper")
    flow = FlowStream(scene, np.random.default_rng(3))
    signal = flow.read(120_000)
    schema = FeatureSchema.from_id(pred.schema_id)
    preset = replace(get_preset("fast"), n_reparam=3)
    results = [r for r in analyze_signal(signal, paper_detector_settings, schema, preset) if r.accepted]
    assert len(results) >= 8 and all(len(r.reparam_features) == 2 for r in results)
    feats = np.stack([r.features for r in results])
    n = np.array([r.burst.core_stop - r.burst.core_start for r in results])
    single = pred.predict(feats, n_samples=n)
    om, _, rr = model.predict_rows(feats)
    assert np.allclose(single["omega"], om, rtol=1e-12) and np.allclose(single["R"], rr, rtol=1e-12)
    averaged = pred.predict(feats, n_samples=n, reparam=[r.reparam_features for r in results])
    direct = model.estimate([np.vstack([r.features, *r.reparam_features]) for r in results], [int(k) for k in n])
    assert np.allclose(averaged["omega"], [e.omega for e in direct], rtol=1e-12)
    assert not np.allclose(averaged["omega"], single["omega"], rtol=1e-9)  # the tails do change the fit
    assert averaged["flags"].dtype == np.int64
    assert [flag_names(int(b)) for b in averaged["flags"]] == [list(e.flags) for e in direct]


def test_live_estimates_follow_the_truth_and_analyze_reproduces_them(tmp_path, pool, paper_detector_settings, capsys):
    path = tmp_path / "run.h5"
    n = 600_000
    rig = virtual_bench(seed=21, paced=False, frame_samples=1024, preset="fast", model="default")
    session = LiveSession(
        rig, driver=build_rig(rig).daq, record=RecordingSettings(path=path), executor=pool, detector=paper_detector_settings,
        max_samples=n, throttle_hz=400_000.0, processing=ProcessingSettings(max_queued_bursts=1024, max_pending=2048),
    )
    live = run(session)
    accepted = [r for r in live if r.accepted]
    assert len(accepted) >= 60 and all(r.has_omega and r.omega_std > 0 and r.R > 0 for r in accepted)
    score = score_against_truth([ResultDigest.of(r) for r in live], session.truth, n)
    good = score.unflagged()
    assert len(good) >= 0.8 * len(accepted)
    est, std, true = (np.array([m[i] for m in good]) for i in range(3))
    rel = np.abs(est - true) / true
    assert np.median(rel) < 0.15  # the bundled model's median error is ~8 %
    assert 0.5 < np.mean(np.abs(est - true) <= std) < 0.9  # σ_Ω is calibrated to ~68 %
    with open_recording(path) as rec:
        assert rec.metadata["model"] == "default" and rec.config["schema"]["id"] == DEFAULT_SCHEMA
        assert [r["omega"] for r in rec.results] == [r.omega for r in live]
    out = tmp_path / "offline.jsonl"
    assert angvel(["analyze", str(path), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "preset fast" in printed and "model default:" in printed and "Student-t CI" in printed
    offline = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["omega"] for r in offline] == [r.omega for r in live]
    assert [r["flags"] for r in offline] == [flag_names(r.flags) for r in live]
    assert all(r["schema"] == DEFAULT_SCHEMA for r in offline)
    # another model on the same recording: the paper's network computes its own (v1) features
    out1 = tmp_path / "paper.jsonl"
    assert angvel(["analyze", str(path), "--model", "paper-mlp", "--out", str(out1), "--quiet"]) == 0
    paper = [json.loads(line) for line in out1.read_text().splitlines()]
    assert len(paper) == len(live) and all(len(r["features"]) == 29 for r in paper if r["features"])
    # a preset the model was not trained on is refused, naming both
    assert angvel(["analyze", str(path), "--preset", "balanced", "--out", str(out1)]) == 2
    assert "trained on features of fitter preset 'fast'" in capsys.readouterr().err


def test_a_model_for_another_scene_or_preset_is_refused(tmp_path, pool):
    other = tmp_path / "other.toml"
    text = (ROOT / "instrument" / "sim" / "scenes" / "paper.toml").read_text()
    assert "noise_std = 2.0" in text
    # another probe (l = 3) is refused before the run starts
    other.write_text(text.replace("l = 4", "l = 3"))
    rig = virtual_bench(seed=1, paced=False, scene=str(other), preset="fast", model="default")
    session = LiveSession(rig, driver=build_rig(rig).daq, executor=pool, max_samples=50_000)
    with pytest.raises(SessionError, match=f"the model wants {DEFAULT_SCHEMA}, but scene .* has 6 Gaussian slots"):
        session.start()
    assert session.stop(5.0)
    # another noise level runs, but outside the exact-scene model's envelope: every estimate is flagged
    other.write_text(text.replace("noise_std = 2.0", "noise_std = 3.0"))
    rig = virtual_bench(seed=1, paced=False, scene=str(other), preset="fast", model="paper-ideal")
    session = LiveSession(rig, driver=build_rig(rig).daq, executor=pool, max_samples=200_000)
    sub = session.subscribe("test", capacity=4096)
    session.start()
    session.wait(60.0)
    assert session.stop(5.0)
    estimated = [r for r in sub.drain() if r.omega is not None]
    assert estimated and all("scene outside the model's envelope" in flag_names(r.flags) for r in estimated)
    rig = virtual_bench(seed=1, paced=False, preset="balanced", model="default")
    session = LiveSession(rig, driver=build_rig(rig).daq, executor=pool, max_samples=50_000)
    with pytest.raises(SessionError, match="trained on features of fitter preset 'fast'; preset 'balanced'"):
        session.start()
    assert session.stop(5.0)


def test_a_model_chooses_the_preset_it_was_trained_on_unless_one_is_given(tmp_path):
    import argparse
    import shutil

    from angvel.instrument.acquire.commands import _rig
    from angvel.instrument.acquire.model import trained_preset_of
    from angvel.instrument.regress.runtime import bundled_model_path

    rig = tmp_path / "rig.toml"
    rig.write_text('[daq]\ndriver = "sim-serial"\n\n[analysis]\npreset = "fast"\nmodel = "none"\n')
    args = argparse.Namespace(rig=rig, seed=0, preset=None, model=None)
    assert _rig(args).analysis.preset == "fast"  # the rig's
    args.model = "paper-mlp"  # trained on balanced features
    assert _rig(args).analysis.preset == "balanced"
    args.preset = "accurate"  # asked for: kept (the session then refuses the mismatch)
    assert _rig(args).analysis.preset == "accurate"

    assert trained_preset_of("none") is None
    copy = tmp_path / "m.onnx"
    shutil.copy(bundled_model_path("paper-mlp"), copy)
    assert trained_preset_of(str(copy)) is None  # no card beside it: nothing to say
    card = json.loads(bundled_model_path("paper-mlp").with_suffix(".json").read_text())
    card["dataset"]["spec"]["preset"] = "fast"
    copy.with_suffix(".json").write_text(json.dumps(card))
    assert trained_preset_of(str(copy)) == "fast"
    copy.with_suffix(".json").write_text("{not json")
    assert trained_preset_of(str(copy)) is None


def test_the_range_flags_follow_what_the_model_was_trained_on(tmp_path):
    """A card's ``feature_support`` (least and largest training value) sets the per-estimate
    range flags; without it the 0.1–99.9 % quantiles do, as on cards made before it."""
    import shutil

    src = bundled_model_path("default")
    dst = tmp_path / "m.onnx"
    shutil.copy(src, dst)
    card = json.loads(src.with_suffix(".json").read_text())
    names = card["feature_names"]
    i_snr = names.index("peak_snr")
    q_hi, s_hi = card["feature_ranges"]["peak_snr"][1], card["feature_support"]["peak_snr"][1]
    assert s_hi > q_hi
    x = np.tile(np.array(card["transform"]["mean"]), (3, 1))  # a row like any other but its SNR
    mask = np.array(card["transform"]["log_mask"])
    x[:, mask] = np.exp(x[:, mask])
    x[:, names.index("duration_10_90")] = np.mean(card["feature_ranges"]["duration_10_90"])
    x[:, i_snr] = [0.5 * (q_hi + s_hi), 1.01 * s_hi, 0.99 * card["feature_support"]["peak_snr"][0]]
    est = OmegaModel(src).estimate([r[None, :] for r in x])
    assert [FLAG_SNR in e.flags for e in est] == [False, True, True]
    del card["feature_support"]
    dst.with_suffix(".json").write_text(json.dumps(card))
    est = OmegaModel(dst).estimate([r[None, :] for r in x])
    assert FLAG_SNR in est[0].flags  # above the 99.9 % quantile
