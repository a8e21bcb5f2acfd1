"""The beam-design study (instrument/design): study files, the run, its cache, its schedulers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from angvel.instrument.design.quick import BurstSet, burst_features, core_span, fit_and_evaluate
from angvel.instrument.design.study import (
    BUDGETS,
    budget_named,
    design_scenes,
    load_study,
    rank_key,
    run_study,
    scaled_budget,
)
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.scene import load_scene

SMALL = """
[study]
name = "small"
base = "paper"
seed = 11

[[design]]
name = "petal-l4"
beam = { kind = "petal", l = 4, w0 = 93.84 }

[[design]]
name = "petal-l4+ring"
beams = [ { kind = "petal", l = 4, w0 = 93.84 }, { kind = "ring", l = 4, w0 = 93.84 } ]
multiplex = { mode = "within_burst", pattern_rate_hz = 4000.0 }
"""


def _without_timings(study: dict) -> dict:
    for d in study["designs"]:
        d.pop("seconds", None)
    return study


@pytest.fixture
def small_study(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    return load_study(f)


def test_the_starter_study_loads_and_every_design_makes_a_scene():
    spec = load_study("designs/starter.toml")
    base = load_scene(spec.base).to_dict()
    assert len(spec.designs) >= 10
    for d in spec.designs:
        scenes = design_scenes(d, base)
        assert len(scenes) == len(d.beams)
        for s in scenes:  # no symmetry of the probe is assumed
            assert s.training.direction == "both" and s.training.phi == (0.0, 2 * np.pi)


@pytest.mark.parametrize("text, match", [
    ("[study]\nname='x'\n", "no \\[\\[design\\]\\]"),
    ("[study]\nseed=-1\n[[design]]\nname='a'\nbeam={kind='ring', l=4, w0=90.0}\n", "seed"),
    ("[study]\n[[design]]\nname='a b'\nbeam={kind='ring', l=4, w0=90.0}\n", "name"),
    ("[study]\n[[design]]\nname='a'\n", "either beam"),
    ("[study]\n[[design]]\nname='a'\nbeam={kind='ring', l=4, w0=90.0}\ncolour='red'\n", "colour"),
    ("[study]\n[[design]]\nname='a'\nbeams=[{kind='ring', l=4, w0=90.0}]\nmultiplex={mode='alternate'}\n",
     "two beams"),
    ("[study]\n[[design]]\nname='a'\nbeam={kind='ring', l=4, w0=90.0}\n[[design]]\nname='a'\n"
     "beam={kind='ring', l=3, w0=90.0}\n", "repeat"),
    ("[study]\nbudget='huge'\n[[design]]\nname='a'\nbeam={kind='ring', l=4, w0=90.0}\n", "budget"),
])
def test_bad_study_files_are_refused_by_name(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=match):
        load_study(f)


def test_budgets_and_their_scaling():
    assert budget_named("quick") is BUDGETS["quick"]
    with pytest.raises(ParameterError, match="huge"):
        budget_named("huge")
    with pytest.raises(ParameterError, match="scale"):
        scaled_budget(BUDGETS["quick"], 0.0)
    tiny = scaled_budget(BUDGETS["quick"], 1e-6)
    assert tiny.limit_transits == 1 and tiny.train == 40 and tiny.full_bursts == 0


def test_quick_features_and_their_errors():
    fs = 100_000.0
    t = np.arange(400) / fs
    burst = np.exp(-((t - 2e-3) / 6e-4) ** 2) * (1 + np.cos(2 * np.pi * 3000 * t))
    f = burst_features(burst, fs)
    assert f.shape == (1 + 64 + 24,) and np.all(np.isfinite(f))
    assert f[0] == pytest.approx(np.log(400 / fs))
    assert core_span(np.zeros(10)) is None and core_span(burst) is not None
    with pytest.raises(ParameterError, match="4 samples"):
        burst_features(burst[:3], fs)
    with pytest.raises(ParameterError, match="fs"):
        burst_features(burst, 0.0)
    empty = BurstSet(np.zeros((5, f.size)), np.ones(5), np.zeros(5, int), np.ones(5))
    with pytest.raises(ParameterError, match="20 training"):
        fit_and_evaluate(empty, empty, 0)


@pytest.mark.slow
def test_a_small_study_gives_identical_results_on_processes_and_on_a_local_cluster(small_study, tmp_path):
    pytest.importorskip("distributed")
    budget = scaled_budget(BUDGETS["quick"], 0.02)
    a = run_study(small_study, tmp_path / "p", budget, scheduler="processes", workers=2)
    b = run_study(small_study, tmp_path / "l", budget, scheduler="local", workers=2)
    ja = _without_timings(json.loads((tmp_path / "p" / "study.json").read_text()))
    jb = _without_timings(json.loads((tmp_path / "l" / "study.json").read_text()))
    assert ja == jb
    assert a.ranking == b.ranking and sorted(a.ranking) == ["petal-l4", "petal-l4+ring"]
    r = {d["name"]: d for d in ja["designs"]}
    mux = r["petal-l4+ring"]
    assert mux["multiplex"]["mode"] == "within_burst" and len(mux["direction_symmetry"]) == 2
    assert r["petal-l4"]["information_limit"]["n_bursts"] >= 1
    assert (tmp_path / "p" / "table.md").read_text().count("|") > 20
    # resuming: every design comes from the cache, and the study is the same
    again = run_study(small_study, tmp_path / "p", budget, scheduler="processes", workers=1)
    assert sorted(again.reused) == sorted(a.ranking)
    assert _without_timings(json.loads((tmp_path / "p" / "study.json").read_text())) == ja
    # a changed budget is another result, not a stale one
    other = run_study(small_study, tmp_path / "p", scaled_budget(BUDGETS["quick"], 0.03), workers=1)
    assert other.reused == []


def test_rank_key_orders_by_the_quick_model_then_the_limit_or_by_fitted_models_when_all_have_one():
    def r(quick, limit, fitted=None):
        return {"quick_model": {"average_relative_50_800": quick},
                "information_limit": {"average_relative_50_800": limit},
                **({"fitted_model": {"average_relative_50_800": fitted}} if fitted is not None else {})}

    designs = [r(0.2, 0.05, 0.04), r(0.1, 0.09, 0.08), r(None, 0.01, 0.2), r(0.1, 0.05, 0.05)]
    assert [designs.index(x) for x in sorted(designs, key=rank_key)] == [3, 1, 0, 2]
    assert [designs.index(x) for x in sorted(designs, key=lambda x: rank_key(x, True))] == [0, 3, 1, 2]


@pytest.mark.slow
def test_a_full_budget_builds_fitted_models_and_resumes_a_quick_study(tmp_path):
    pytest.importorskip("torch")
    f = tmp_path / "one.toml"
    f.write_text('[study]\nname = "one"\nseed = 3\n[[design]]\nname = "petal-l4"\n'
                 'beam = { kind = "petal", l = 4, w0 = 93.84 }\n')
    spec = load_study(f)
    quick = run_study(spec, tmp_path / "s", scaled_budget(BUDGETS["quick"], 0.01), workers=1)
    assert quick.results[0].get("fitted_model") is None
    full_budget = scaled_budget(BUDGETS["full"], 0.01)
    full = run_study(spec, tmp_path / "s", full_budget, workers=1)
    assert full.reused == ["petal-l4"]  # the measurements come from the quick study's cache
    fitted = full.results[0]["fitted_model"]
    assert fitted["n_bursts"] == full_budget.full_bursts and 0 < fitted["average_relative_50_800"]
    assert (tmp_path / "s" / "table.md").read_text().count("%") > 5
