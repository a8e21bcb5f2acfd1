"""The run check's radius probe (instrument/regress/radiusprobe.py): a per-burst reading of the
tracer size from the burst's shape, fitted on a set with known radii, told the run's stated
conditions, and judged per run by the median reading against the model's radius envelope."""

from __future__ import annotations

import base64
import copy
import math

import numpy as np
import pytest
from condition_helpers import paper_lab_conditions

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.radiusprobe import (
    MEDIAN_Z,
    STATE_NAMES,
    RadiusProbe,
    declared_state,
    probe_columns,
    train_radius_probe,
)
from angvel.instrument.regress.runcheck import BurstSummary, ModelExpectation, RunCheck
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.sim.scene import load_scene, scene_from_dict

SCHEMA = FeatureSchema(8, 4)
NAMES = SCHEMA.names
PEDESTAL_EFFECT = 4.0  # how much a pedestal moves the synthetic shape input, per unit pedestal


def synthetic_set(n: int, rng: np.random.Generator) -> TrainingSet:
    """Transits whose ``shape_1`` input is ln r plus a pedestal's shift plus noise: the probe
    must find r, and does better when told the pedestal."""
    r = np.exp(rng.uniform(math.log(13.0), math.log(31.0), n))
    cond = paper_lab_conditions(r, rng)
    x = rng.normal(0.0, 1.0, (n, len(NAMES)))
    for name in ("rect_time", "duration_10_90"):
        x[:, NAMES.index(name)] = 1e-3 * np.exp(rng.normal(0, 0.1, n))
    x[:, NAMES.index("peak_snr")] = 100.0
    x[:, NAMES.index("shape_1")] = np.log(r) + PEDESTAL_EFFECT * cond["pedestal"] + rng.normal(0, 0.05, n)
    return TrainingSet(
        features=x, omega=rng.uniform(50, 1040, n), R=rng.uniform(100, 920, n), D=rng.uniform(300, 700, n),
        phi=rng.uniform(0.4, 1.2, n), burst=np.arange(n), reparam=np.zeros(n, dtype=np.int64),
        core_samples=np.full(n, 500), status=[""] * n, schema=SCHEMA.id, spec={"seed": 3},
        scene_hash="synthetic", conditions=cond,
    )


@pytest.fixture(scope="module")
def fitted() -> tuple[dict, dict, TrainingSet]:
    ts = synthetic_set(8000, np.random.default_rng(1))
    table, report = train_radius_probe(ts, np.random.default_rng(2), max_epochs=40, patience=5)
    return table, report, ts


def test_the_probe_reads_the_radius_better_when_told_the_runs_conditions(fitted):
    table, report, ts = fitted
    k, u = report["known"], report["unknown"]
    # the shape input carries ln r with 0.05 of noise; an unknown pedestal adds 4 × U(0, 0.05)
    assert 0.85 < k["mean_slope"] < 1.1 and 0.8 < u["mean_slope"] < 1.1
    assert k["residual_sd"] < 0.075
    assert u["residual_sd"] > k["residual_sd"] * 1.15  # the pedestal's spread, sd 0.058, not known
    probe = RadiusProbe(table)
    x = ts.features[:5]
    state = {c: float(ts.conditions[c][0]) for c in STATE_NAMES}
    told = probe.read(x[:1], state)[0]
    # told the pedestal, the reading takes it off: back near the known response at its radius
    assert told == pytest.approx(probe.response(float(ts.conditions["particle_radius"][0]), True), abs=0.2)
    assert probe.read(x, None).shape == (5,)


def test_the_card_table_round_trips_and_refuses_a_tampered_one(fitted):
    table, _, ts = fitted
    probe = RadiusProbe(copy.deepcopy(table))
    assert probe.n_features == len(NAMES) and probe.fitted_radius[0] >= 13.0
    bad = copy.deepcopy(table)
    bad["onnx_base64"] = base64.b64encode(b"not a graph").decode()
    with pytest.raises(ParameterError, match="SHA-256"):
        RadiusProbe(bad)
    bad = copy.deepcopy(table)
    del bad["known"]["spread_bound"]
    with pytest.raises(ParameterError, match="malformed"):
        RadiusProbe(bad)
    bad = copy.deepcopy(table)
    del bad["known"]
    with pytest.raises(ParameterError, match="malformed"):
        RadiusProbe(bad)
    bad = copy.deepcopy(table)
    bad["state_std"] = bad["state_std"][:-1]
    with pytest.raises(ParameterError, match="condition scales"):
        RadiusProbe(bad)
    with pytest.raises(ParameterError, match="features"):
        probe.read(np.zeros((2, 5)))
    with pytest.raises(ParameterError, match="missing"):
        probe.read(ts.features[:1], {"noise_std": 2.0})


def test_expected_readings_widen_with_fewer_bursts_and_hold_the_envelope(fitted):
    probe = RadiusProbe(fitted[0])
    for known in (True, False):
        lo5, hi5 = probe.expected_readings((17.6, 22.7), known, 500)
        lo1, hi1 = probe.expected_readings((17.6, 22.7), known, 50)
        assert lo1 < lo5 < hi5 < hi1
        c = probe.cases["known" if known else "unknown"]
        edge = probe.response(17.6, known)
        assert lo5 == pytest.approx(edge - c["bias_bound"] - MEDIAN_Z * 1.2533 * c["residual_sd"] / math.sqrt(500))
        for r in (14.0, 20.0, 30.0, 40.0):  # inside the fitted radii, and beyond them along the end segment
            assert probe.radius_of(probe.response(r, known), known) == pytest.approx(r, rel=0.01 if r < 31 else 0.3)
    with pytest.raises(ParameterError):
        probe.expected_readings((22.7, 17.6), True, 50)
    with pytest.raises(ParameterError):
        probe.expected_readings((17.6, 22.7), True, 0)


def test_a_set_without_conditions_or_with_too_few_transits_is_refused():
    ts = synthetic_set(400, np.random.default_rng(4))
    with pytest.raises(ParameterError, match="too few"):
        train_radius_probe(ts, np.random.default_rng(0), max_epochs=1)
    from dataclasses import replace

    with pytest.raises(ParameterError, match="conditions"):
        train_radius_probe(replace(ts, conditions=None), np.random.default_rng(0), max_epochs=1)
    with pytest.raises(ParameterError, match="shape inputs"):
        probe_columns(FeatureSchema(8, 1).names)


def test_declared_state_is_told_only_when_the_scene_fixes_every_per_run_condition():
    paper = declared_state(load_scene("paper"))
    assert paper == {"noise_std": 2.0, "gain": 1.0, "offset": 0.0, "waist": 1.0, "imbalance": 1.0,
                     "phase_error": 0.0, "ellipticity": 1.0, "pedestal": 0.0, "pixel_snap": 0.0}
    assert declared_state(load_scene("paper-lab")) is None  # it draws them per run
    d = load_scene("paper").to_dict()
    d["nuisance"] = {"pedestal": {"dist": "uniform", "low": 0.03, "high": 0.03},
                     "gain": {"dist": "uniform", "low": 2.0, "high": 2.0}}
    fixed = declared_state(scene_from_dict(d))
    assert fixed["pedestal"] == pytest.approx(0.03) and fixed["gain"] == pytest.approx(2.0)
    d["nuisance"] = {"pixel_snap": 0.25}  # a probability: each run is snapped or not
    assert declared_state(scene_from_dict(d)) is None
    d["nuisance"] = {"pixel_snap": 1.0}
    assert declared_state(scene_from_dict(d))["pixel_snap"] == 1.0


_IDENTITY = np.log(np.array([10.0, 20.0, 40.0]))


class _Probe:
    """A radius probe whose reading is ln r itself (an identity response curve): the run
    check's logic alone."""

    cases = {c: {"at": _IDENTITY, "curve": _IDENTITY, "residual_sd": 0.1, "bias_bound": 0.02, "spread_bound": 0.1}
             for c in ("known", "unknown")}

    def read(self, features, state=None):
        return np.asarray(features)[:, 0]

    response = RadiusProbe.response
    radius_of = RadiusProbe.radius_of
    expected_readings = RadiusProbe.expected_readings
    max_spread = RadiusProbe.max_spread


def _expectation() -> ModelExpectation:
    return ModelExpectation(model="m", noise_std=None, peak_snr=None, duration=None, n_samples=None,
                            radius=(17.6, 22.7), radius_probe=_Probe(), radius_state=None, radius_spread=0.05)


def _run(check: RunCheck, radii: np.ndarray, rng: np.random.Generator) -> list[str]:
    warnings = []
    for r in radii:
        w = check.add(BurstSummary(noise_sigma=2.0, peak_snr=100.0, duration=1e-3, n_samples=500,
                                   radius_reading=float(math.log(r) + rng.normal(0, 0.1))))
        if w:
            warnings.append(w)
    return warnings


@pytest.mark.parametrize("median", [17.6, 20.0, 22.7])
def test_a_run_of_tracers_inside_the_envelope_is_not_warned_about(median):
    rng = np.random.default_rng(5)
    radii = median * np.exp(rng.normal(0, 0.05, 3000))  # polydisperse, CV 5 %
    assert _run(RunCheck(_expectation()), radii, rng) == []


@pytest.mark.parametrize("median, word", [(14.0, "smaller"), (26.0, "larger")])
def test_a_run_of_tracers_30_percent_off_is_warned_about_once(median, word):
    rng = np.random.default_rng(6)
    (w,) = _run(RunCheck(_expectation()), np.full(400, median), rng)
    assert f"{word} than the model's 17.6–22.7 px" in w and "train a model for this scene" in w
    size = float(w.split("tracers of about ")[1].split(" px")[0])
    assert size == pytest.approx(median, rel=0.03)


def test_a_run_whose_bursts_disagree_about_the_tracers_size_is_warned_about():
    """Readings centred inside the envelope but scattered as no single size distribution makes
    them (another beam): the spread criterion, not the median, warns."""
    rng = np.random.default_rng(8)
    radii = 20.0 * np.exp(rng.normal(0, 0.2, 600))  # with the probe's 0.1: an sd of 0.22 of ln r
    (w,) = _run(RunCheck(_expectation()), radii, rng)
    assert "vary more than tracers of the model's sizes" in w
    most = _Probe().max_spread((17.6, 22.7), 0.05, False, 500)
    assert most == pytest.approx(math.hypot(0.1, 0.05) * (1 + MEDIAN_Z * 1.166 / math.sqrt(500)))


def test_a_card_without_a_probe_does_not_judge_the_tracers():
    e = ModelExpectation(model="m", noise_std=None, peak_snr=None, duration=None, n_samples=None)
    assert e.read_radius(np.zeros((3, 4))) is None
    assert _run(RunCheck(e), np.full(300, 40.0), np.random.default_rng(7)) == []


def test_angvel_model_probe_refuses_a_set_it_cannot_fit_a_probe_on(tmp_path, capsys):
    """The command checks the set before it trains: its tracer sizes must reach beyond the
    model's envelope on both sides, and its bursts must be detected with the model's tuning."""
    import shutil

    from angvel.instrument.cli import main
    from angvel.instrument.regress.dataset import DatasetSpec, build_dataset
    from angvel.instrument.regress.runtime import bundled_model_path

    model = tmp_path / "copy.onnx"
    shutil.copy(bundled_model_path("default"), model)
    shutil.copy(bundled_model_path("default").with_suffix(".json"), model.with_suffix(".json"))
    card_before = model.with_suffix(".json").read_text()
    lab = tmp_path / "lab.h5"
    build_dataset(DatasetSpec("paper-lab", 12, seed=3, chunk_size=12, preset="fast", n_reparam=1, schema_version=4),
                  lab, workers=1)
    assert main(["model", "probe", "--model", str(model), "--dataset", str(lab)]) == 2
    assert "must reach 10 % beyond the model's envelope" in capsys.readouterr().err
    wide = tmp_path / "wide.h5"
    build_dataset(DatasetSpec("paper-lab-radius-probe", 12, seed=3, chunk_size=12, preset="fast", n_reparam=1,
                              schema_version=4), wide, workers=1)
    assert main(["model", "probe", "--model", str(model), "--dataset", str(wide)]) == 2
    assert "make the set with --detector-scene paper-lab" in capsys.readouterr().err
    assert model.with_suffix(".json").read_text() == card_before  # nothing written


def test_the_run_check_reports_the_tracer_radius_it_reads_once_it_has_enough_bursts():
    rng = np.random.default_rng(9)
    check = RunCheck(_expectation(), min_bursts=50)
    _run(check, np.full(49, 21.0), rng)
    assert check.tracer_radius() is None
    _run(check, np.full(300, 21.0), rng)
    assert check.tracer_radius() == pytest.approx(21.0, rel=0.02)
    e = ModelExpectation(model="m", noise_std=None, peak_snr=None, duration=None, n_samples=None)
    assert RunCheck(e).tracer_radius() is None
