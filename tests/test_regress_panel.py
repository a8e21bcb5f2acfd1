"""Evaluating against mismatch: panels of scenes, their metrics, and a model that refuses a scene."""

from __future__ import annotations

import json

import numpy as np
import pytest

from angvel.instrument.errors import SceneError
from angvel.instrument.regress.panel import evaluate_panel, format_panel, load_panel, panel_metrics, write_panel
from angvel.instrument.regress.runtime import resolve_model


def test_the_standard_panel_changes_what_it_says(paper_scene):
    scenes = load_panel("standard")
    panel = {p.label: p.scene for p in scenes}
    assert len(panel) == 13
    cut = {p.label: p.flank_cut for p in scenes}
    assert cut["flanks < 2% → noise"] == 0.02 and all(v is None for k, v in cut.items() if k.startswith("n"))
    assert panel["flanks < 2% → noise"].content_hash() == paper_scene.content_hash()
    assert panel["nominal"].content_hash() == paper_scene.content_hash()
    assert panel["noise x3"].detector.noise_std == pytest.approx(3 * paper_scene.detector.noise_std)
    assert panel["radius -10%"].particle.radius == pytest.approx(18.0)
    assert panel["waist +3%"].beam.w0 == pytest.approx(1.03 * paper_scene.beam.w0)
    assert panel["gain x2, drift"].nuisance.gain_drift is not None
    assert panel["petal imbalance 0.92"].nuisance.imbalance.envelope() == (0.92, 0.92)
    assert panel["pixel-snapped"].pixel_snap
    beyond = {p.label: p.scene for p in load_panel("beyond")}
    assert beyond["l = 3"].beam.l == 3


def test_the_lab_runs_panel_is_what_its_generator_draws_and_each_run_lies_inside_the_envelope():
    from importlib import resources

    from angvel.instrument.errors import ParameterError
    from angvel.instrument.regress.panel import LAB_RUNS, lab_runs_panel
    from angvel.instrument.sim.scene import load_scene

    text = (resources.files("angvel.instrument.regress") / "panels" / "lab-runs.toml").read_text()
    assert text == lab_runs_panel(*LAB_RUNS)  # the committed file is the seeded draw, not hand-edited
    runs = load_panel("lab-runs")
    assert len(runs) == LAB_RUNS[1] and len({p.scene.content_hash() for p in runs}) == LAB_RUNS[1]
    lab = load_scene("paper-lab")
    model = resolve_model("default")
    for p in runs:
        # one draw per run: every per-run nuisance fixed, the tracer radius still drawn per transit
        assert p.scene.nuisance.noise_std.is_fixed and p.scene.nuisance.ellipticity.is_fixed
        assert p.scene.nuisance.particle_radius == lab.nuisance.particle_radius
        lo, hi = lab.nuisance.noise_std.envelope()
        assert lo <= p.scene.nuisance.noise_std.sample(np.random.default_rng(0)) <= hi
        assert model.check_scene(p.scene).inside, p.label
    assert lab_runs_panel("paper-lab", 3, 1) != lab_runs_panel("paper-lab", 3, 2)
    with pytest.raises(SceneError, match="no per-run nuisance"):
        lab_runs_panel("paper", 3, 1)
    for bad in (0, 2.5, True):
        with pytest.raises(ParameterError, match=repr(bad)):
            lab_runs_panel("paper-lab", bad, 1)


@pytest.mark.parametrize(
    "text, match",
    [
        ('base = "paper"\n', "no \\[\\[scene\\]\\]"),
        ('base = "paper"\nwhat = 1\n[[scene]]\nname = "a"\n', "unknown key 'what'"),
        ('[[scene]]\nname = "a"\nscale = { "detector.noise_std" = "x2" }\n', "finite number"),
        ('[[scene]]\nname = "a"\nscale = { "beam.kind" = 2.0 }\n', "cannot scale 'beam.kind'"),
        ('[[scene]]\nname = "a"\nset = { "detector.noise_std" = -1.0 }\n', "scene 'a'"),
        ('[[scene]]\nname = "a"\nnoise = 2\n', "unknown key 'noise'"),
        ('[[scene]]\nname = "a"\nflank_cut = 1.0\n', "flank_cut must be a fraction"),
        ('[[scene]]\nname = "a"\nflank_cut = true\n', "flank_cut must be a fraction"),
    ],
)
def test_bad_panels_name_the_entry(tmp_path, text, match):
    p = tmp_path / "panel.toml"
    p.write_text(text)
    with pytest.raises(SceneError, match=match):
        load_panel(p)


def test_a_missing_panel_lists_the_built_in_ones(tmp_path):
    with pytest.raises(SceneError, match="standard, beyond"):
        load_panel(tmp_path / "nope.toml")


def test_panel_metrics_on_known_numbers():
    true = np.full(100, 400.0)
    pred = true * (1 + np.r_[np.full(50, 0.02), np.full(50, -0.04)])
    sd = np.full(100, 10.0)
    flagged = np.r_[np.zeros(80, bool), np.ones(20, bool)]
    m = panel_metrics(pred, sd, true, flagged, n_transits=125)
    assert m["all"]["median_abs_rel_error"] == pytest.approx(0.03)
    assert m["all"]["coverage"] == pytest.approx(0.5)  # |err| 8 ≤ 10 for half, 16 > 10 for the rest
    assert m["unflagged"]["n"] == 80
    assert m["flagged_fraction"] == pytest.approx(0.2)
    assert m["unflagged_fraction_of_transits"] == pytest.approx(80 / 125)
    empty = panel_metrics(pred, sd, true, np.ones(100, bool), 100)
    assert empty["unflagged"]["n"] == 0 and empty["unflagged"]["coverage"] is None


@pytest.mark.slow
def test_a_small_panel_runs_and_refuses_another_beam(tmp_path):
    panel_file = tmp_path / "p.toml"
    panel_file.write_text(
        'base = "paper"\n[[scene]]\nname = "noise x2"\nscale = { "detector.noise_std" = 2.0 }\n'
        '[[scene]]\nname = "l = 3"\nset = { "beam.l" = 3, "training.phi" = [0.5236, 1.5708] }\n'
    )
    model = resolve_model("paper-ideal")  # the exact-paper-scene model: noise × 2 is outside it
    report = evaluate_panel([model], load_panel(panel_file), seed=4242, n_bursts=40,
                            cache_dir=tmp_path / "cache", workers=1, log=lambda s: None)
    rows = {r["scene"]: r for r in report["rows"]}
    assert "l is 3, the model's is 4" in rows["l = 3"]["refused"]
    noisy = rows["noise x2"]
    assert noisy["all"]["n"] > 20
    assert "noise_std [4, 4] is not inside" in " ".join(noisy["outside"])
    assert 0.0 <= noisy["flagged_fraction"] <= 1.0
    # the held-out set is cached: a second run builds nothing new
    files = sorted(p.name for p in (tmp_path / "cache").glob("heldout*.h5"))
    assert len(files) == 1  # noise x2 (l = 3 is refused before any transit is made)
    again = evaluate_panel([model], load_panel(panel_file), seed=4242, n_bursts=40,
                           cache_dir=tmp_path / "cache", workers=1, log=lambda s: None)
    assert sorted(p.name for p in (tmp_path / "cache").glob("heldout*.h5")) == files
    assert again["rows"] == report["rows"]
    pj, _ = write_panel(report, tmp_path / "out")
    assert json.loads(pj.read_text())["rows"][0]["model"] == model.name
    assert "refused" in format_panel(report)
