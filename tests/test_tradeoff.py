"""``angvel tradeoff`` (instrument/regress/tradeoff.py): the rows and their JSON keys, valid
(model, preset) pairs only, the seed of a model's training refused, every row on the same
held-out transits, the 1-member cut of an ensemble's ONNX graph, and the Pareto front."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
import pytest

from angvel.instrument.cli import build_parser, main
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, first_parameterizations, load_dataset
from angvel.instrument.regress.errors import ModelMismatchError
from angvel.instrument.regress.onnx_graph import LEGACY_LOG_VARIANCE_RANGE, bounded_log_variance
from angvel.instrument.regress.runtime import resolve_model
from angvel.instrument.regress.tradeoff import (ROW_KEYS, TradeoffPlan, TradeoffRow,
                                                format_table, member_subset, pareto_front, run_tradeoff,
                                                training_seeds, transits_digest, valid_pairs, write_figure,
                                                write_json)

N_BURSTS = 60


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """One small trade-off: paper-ideal (2 members, trained on fast with n_reparam 3) against
    every preset, 60 held-out transits."""
    out = tmp_path_factory.mktemp("tradeoff")
    plan = TradeoffPlan(scene="paper", models=("paper-ideal",), n_bursts=N_BURSTS, seed=1001, repeats=1)
    return run_tradeoff(plan, out, workers=1), out


@pytest.mark.slow
def test_json_has_exactly_the_keys_and_no_nan(measured):
    res, out = measured
    path = write_json(res.rows, out)

    def no_nan(text):
        raise AssertionError(f"{text} in tradeoff.json")

    rows = json.loads(path.read_text(), parse_constant=no_nan)
    assert isinstance(rows, list) and len(rows) == len(res.rows)
    for r in rows:
        assert list(r) == list(ROW_KEYS)
        assert "live_rate_hz" not in r
        assert r["fits_per_s_per_core"] > 0
        for k in ("avg_rel_sigma", "median_abs_rel_error", "coverage"):
            assert r[k] is None or (isinstance(r[k], float) and math.isfinite(r[k]))
        assert 0.0 <= r["acceptance"] <= 1.0 and 0.0 <= r["flagged"] <= 1.0
    png = write_figure(res.rows, out)
    assert png is not None and png.stat().st_size > 1000


@pytest.mark.slow
def test_one_row_per_valid_pair_reparam_and_members_invalid_pairs_noted(measured):
    res, _ = measured
    got = sorted((r.model, r.preset, r.n_reparam, r.members) for r in res.rows)
    assert got == [("paper-ideal", "fast", n, m) for n in (1, 3) for m in (1, 2)]
    for preset in ("balanced", "accurate"):
        assert any(f"skipped paper-ideal with preset {preset}" in n for n in res.notes), res.notes
    table = format_table(res.rows)
    assert len(table.splitlines()) == 2 + len(res.rows)


@pytest.mark.slow
def test_every_row_is_computed_on_the_same_transits(measured):
    res, out = measured
    assert res.n_transits == N_BURSTS
    assert {r.n_transits for r in res.rows} == {N_BURSTS}
    assert len({r.transits_sha256 for r in res.rows}) == 1
    # the fitter was timed on the same bursts for every row: one fit time per n_reparam
    fit = {r.n_reparam: r.fit_s for r in res.rows}
    assert all(r.fit_s == fit[r.n_reparam] for r in res.rows)
    assert fit[3] > fit[1]  # three parameterizations cost more than one
    (h5,) = out.glob("heldout_seed1001_*.h5")
    assert transits_digest(h5) == (N_BURSTS, res.rows[0].transits_sha256)


def test_the_first_parameterizations_are_what_an_n_reparam_1_set_holds(tmp_path):
    spec = dict(scene="paper", n_bursts=40, seed=1001, chunk_size=250, preset="fast", schema_version=2)
    build_dataset(DatasetSpec(n_reparam=3, **spec), tmp_path / "r3.h5", workers=1)
    build_dataset(DatasetSpec(n_reparam=1, **spec), tmp_path / "r1.h5", workers=1)
    view = first_parameterizations(load_dataset(tmp_path / "r3.h5"), 1)
    one = load_dataset(tmp_path / "r1.h5")
    np.testing.assert_array_equal(view.features, one.features)
    np.testing.assert_array_equal(view.burst, one.burst)
    assert view.acceptance == one.acceptance
    assert transits_digest(tmp_path / "r3.h5") == transits_digest(tmp_path / "r1.h5")


def test_a_training_seed_is_refused_by_name():
    model = resolve_model("paper-ideal")
    seed = sorted(training_seeds(model))[0]
    with pytest.raises(ModelMismatchError, match=rf"--seed {seed} .*paper-ideal"):
        run_tradeoff(TradeoffPlan(models=("paper-ideal",), seed=seed, n_bursts=10), "/nonexistent/never-made")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["tradeoff", "--model", "paper-mlp", "--seed", "1", "--out", "/nonexistent/never-made"])
    assert code == 2 and "--seed 1 is a seed model 'paper-mlp' was trained on" in err.getvalue()


def test_only_the_training_preset_pairs_with_a_model():
    specs = ("default", "paper-ideal", "paper-mlp")
    models = [resolve_model(s) for s in specs]
    pairs, notes = valid_pairs(specs, models, ("fast", "balanced", "accurate"))
    assert sorted((p.model.name, p.preset) for p in pairs) == [
        ("default", "fast"), ("paper-ideal", "fast"), ("paper-mlp", "balanced")]
    assert len(notes) == 6 and all(n.startswith("skipped ") for n in notes)
    with pytest.raises(ModelMismatchError, match="no valid"):
        run_tradeoff(TradeoffPlan(models=("paper-ideal",), presets=("balanced",), n_bursts=10), "/nonexistent/x")


def test_a_model_the_scene_cannot_evaluate_is_refused_or_skipped_with_a_note(tmp_path):
    import shutil

    from angvel.instrument.regress.runtime import bundled_model_path

    src = bundled_model_path("paper-ideal")
    shutil.copy(src, tmp_path / "narrow.onnx")
    card = json.loads(src.with_suffix(".json").read_text())
    card["name"] = "narrow"
    card["training_ranges"]["omega"] = [100.0, 800.0]  # does not cover paper's 50–1040 rad/s
    (tmp_path / "narrow.json").write_text(json.dumps(card))
    narrow = str(tmp_path / "narrow.onnx")
    with pytest.raises(ModelMismatchError, match=r"'narrow' was trained on Ω in \[100.0, 800.0\]"):
        run_tradeoff(TradeoffPlan(models=(narrow,), n_bursts=10), tmp_path / "out")
    with pytest.raises(ModelMismatchError, match="no valid.*skipped narrow: model 'narrow' was trained on Ω"):
        run_tradeoff(TradeoffPlan(models=(narrow,), n_bursts=10, skip_unfit=True), tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything was simulated


def test_bad_plans_name_the_value():
    with pytest.raises(ParameterError, match="-3"):
        TradeoffPlan(n_bursts=-3)
    with pytest.raises(ParameterError, match="'turbo'"):
        TradeoffPlan(presets=("turbo",))
    with pytest.raises(ParameterError, match="twice"):
        TradeoffPlan(models=("default", "default"))


def test_the_command_is_registered_with_seed_1001_and_live_off_by_default():
    args = build_parser().parse_args(["tradeoff", "--out", "x"])
    assert args.seed == 1001 and args.model is None and args.preset is None and args.n_bursts == 600
    assert args.live is False and args.live_trial_seconds == 8.0
    args = build_parser().parse_args(["tradeoff", "--out", "x", "--live", "--live-trial-seconds", "3"])
    assert args.live is True and args.live_trial_seconds == 3.0


def _numpy_member(proto, k: int, x: np.ndarray, log_variance_range=LEGACY_LOG_VARIANCE_RANGE) -> tuple[np.ndarray, np.ndarray]:
    """(Ω, σ_Ω) of member ``k`` of a gaussian-head graph, computed in numpy from its weights
    (``log_variance_range``: the card's bounds on ln σ²)."""
    from onnx import numpy_helper

    w = {t.name: numpy_helper.to_array(t).astype(np.float64) for t in proto.graph.initializer}
    z = np.where(w["log_mask"] > 0, np.log(np.maximum(x, 0) + w["eps"]), x)
    h = (z - w["mean"]) * w["inv_std"]
    j = 0
    while f"m{k}_W{j}" in w:
        h = h @ w[f"m{k}_W{j}"] + w[f"m{k}_b{j}"]
        if f"m{k}_W{j + 1}" in w:
            h = np.maximum(h, 0)
        j += 1
    mu, lv = h[:, 0], bounded_log_variance(h[:, 1], log_variance_range)
    om = np.exp(mu)
    return om, om * np.sqrt(np.exp(lv)) * float(w["calib"])


def test_a_one_member_cut_runs_member_zero_alone_and_all_members_is_the_model(tmp_path):
    onnx = pytest.importorskip("onnx")
    model = resolve_model("paper-ideal")
    assert model.card["members"] == 2
    rng = np.random.default_rng(5)
    lo = np.array(model.card["transform"]["mean"])
    x = np.abs(lo + 0.1 * rng.standard_normal((16, lo.size)))  # positive, near the training features
    x = np.asarray(x, dtype=np.float32).astype(np.float64)
    full = member_subset(model, 2, tmp_path)
    for a, b in zip(full.predict_rows(x), model.predict_rows(x)):
        np.testing.assert_array_equal(a, b)
    one = member_subset(model, 1, tmp_path)
    assert one.card["members"] == 1 and one.name == model.name
    names = {t.name for t in onnx.load(str(one.path)).graph.initializer}
    assert not any(n.startswith("m1_") for n in names) and "m0_W0" in names
    om, sd, _ = one.predict_rows(x)
    want_om, want_sd = _numpy_member(onnx.load(str(model.path)), 0, x.astype(np.float32).astype(np.float64),
                                     model.card.get("log_variance_range", LEGACY_LOG_VARIANCE_RANGE))
    np.testing.assert_allclose(om, want_om, rtol=1e-4)
    np.testing.assert_allclose(sd, want_sd, rtol=1e-3)
    assert not np.allclose(om, model.predict_rows(x)[0], rtol=1e-6)
    with pytest.raises(ParameterError, match="got 3"):
        member_subset(model, 3, tmp_path)


def test_pareto_front_on_a_synthetic_table():
    pts = [
        (100.0, 0.10),   # 0 fastest: front
        (50.0, 0.05),    # 1 front
        (50.0, 0.07),    # 2 dominated by 1 (same speed, worse)
        (10.0, 0.05),    # 3 dominated by 1 (slower, same σ)
        (5.0, 0.01),     # 4 front: the most accurate
        (80.0, 0.20),    # 5 dominated by 0
        (20.0, None),    # 6 no σ: never on the front
        (float("nan"), 0.001),  # 7 not finite: never on the front
        (5.0, 0.01),     # 8 a tie with 4: neither dominates the other
    ]
    assert pareto_front(pts) == [True, True, False, False, True, False, False, False, True]
    assert pareto_front([]) == []


def test_row_json_is_exactly_the_row_keys():
    row = TradeoffRow("fast", "m", 1, 1, 10.0, None, 0.1, 0.7, 1.0, 0.0, n_transits=5, transits_sha256="x")
    assert list(row.to_json()) == list(ROW_KEYS) and row.to_json()["avg_rel_sigma"] is None


# --------------------------------------------------------------------------- the GUI's label


def _table(path):
    rows = [
        TradeoffRow("fast", "paper-ideal", 1, 1, 150.0, 0.05, 0.02, 0.6, 1.0, 0.03),
        TradeoffRow("fast", "paper-ideal", 1, 2, 149.0, 0.038, 0.02, 0.7, 1.0, 0.05),
        TradeoffRow("fast", "paper-ideal", 3, 2, 80.0, 0.031, 0.02, 0.7, 1.0, 0.07),
        TradeoffRow("balanced", "paper-mlp", 1, 1, 40.0, None, 0.15, 0.8, 0.99, 0.01),
    ]
    write_json(rows, path)
    return path / "tradeoff.json"


def test_the_bundled_table_has_a_row_for_every_bundled_pair():
    from angvel.instrument.regress.tradeoff import live_row, load_tradeoff

    rows = load_tradeoff()
    for model, preset in (("default", "fast"), ("paper-ideal", "fast"), ("paper-mlp", "balanced")):
        row = live_row(rows, preset, model)
        assert row is not None and row["n_reparam"] == 1 and row["fits_per_s_per_core"] > 0
    with pytest.raises(ParameterError, match="nowhere.json"):
        load_tradeoff("/nonexistent/nowhere.json")


def test_the_controls_show_the_chosen_pairs_expected_sigma_and_throughput(qtbot, tmp_path):
    pytest.importorskip("PySide6")
    from angvel.gui.panels.controls import ControlsPanel

    panel = ControlsPanel(tmp_path, tradeoff_table=_table(tmp_path))
    qtbot.addWidget(panel)
    panel.model.setCurrentText("paper-ideal")  # chooses its training preset, fast
    assert panel.preset.currentText() == "fast"
    # the live fitter's n_reparam for fast (1) and all the members: the 2-member row
    assert panel.expected.text() == "±3.8 % σ/Ω, 149 bursts/s/core, 5.0 % flagged"
    panel.preset.setCurrentText("accurate")
    assert panel.expected.text() == "no measured trade-off for paper-ideal with accurate"
    panel.model.setCurrentText("paper-mlp")
    assert panel.expected.text() == "σ/Ω not determined, 40 bursts/s/core, 1.0 % flagged"
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    broken = ControlsPanel(tmp_path, tradeoff_table=bad)
    qtbot.addWidget(broken)
    assert broken.expected.text() == "no trade-off table" and "bad.json" in broken.expected.toolTip()
