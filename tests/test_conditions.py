"""A run's stated conditions as network inputs (instrument/regress/conditions.py) and the Ω
model told them (train.py ``conditions=True``, the runtime's ``extra`` input)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from condition_helpers import paper_lab_conditions

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.conditions import (
    OMEGA_CONDITION_NAMES,
    RUN_CONDITION_NAMES,
    ConditionInputs,
    declared_conditions,
    training_masks,
)
from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.errors import DatasetError, ModelError
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.sim.scene import load_scene, scene_from_dict

SCHEMA = FeatureSchema(8, 4)
NAMES = SCHEMA.names


def test_the_paper_scene_states_every_condition_at_its_nominal_value():
    state = declared_conditions(load_scene("paper"))
    assert set(state) == set(OMEGA_CONDITION_NAMES)
    assert state == {"noise_std": 2.0, "gain": 1.0, "offset": 0.0, "waist": 1.0, "imbalance": 1.0,
                     "phase_error": 0.0, "ellipticity": 1.0, "pedestal": 0.0, "pixel_snap": 0.0,
                     "particle_radius": 20.0}  # its tracers are all of one size


def test_paper_lab_states_nothing_and_a_partly_fixed_scene_states_what_it_fixes():
    assert declared_conditions(load_scene("paper-lab")) == {}  # every condition is drawn
    d = copy.deepcopy(load_scene("paper-lab").to_dict())
    d["nuisance"]["waist"] = {"dist": "fixed", "value": 1.03}
    d["nuisance"]["gain"] = {"dist": "fixed", "value": 2.0}
    d["nuisance"]["pixel_snap"] = 1.0
    state = declared_conditions(scene_from_dict(d))
    # a fixed gain is the scene's nominal gain times it, as the simulator runs it
    assert state == {"waist": 1.03, "gain": 2.0 * d["detector"]["gain"], "pixel_snap": 1.0}
    del d["nuisance"]["particle_radius"]  # tracers of the scene's one radius
    assert declared_conditions(scene_from_dict(d))["particle_radius"] == d["particle"]["radius"]
    d["nuisance"]["particle_radius"] = {"dist": "fixed", "value": 17.5}
    assert declared_conditions(scene_from_dict(d))["particle_radius"] == 17.5


def test_a_noiseless_scene_states_no_noise():
    d = copy.deepcopy(load_scene("paper").to_dict())
    d["detector"]["noise_std"] = 0.0
    state = declared_conditions(scene_from_dict(d))
    assert "noise_std" not in state and state["waist"] == 1.0


def _inputs(names=OMEGA_CONDITION_NAMES) -> ConditionInputs:
    k = len(names)
    return ConditionInputs(names, np.zeros(k), np.ones(k))


def test_rows_say_which_conditions_are_told():
    inp = _inputs()
    k = len(OMEGA_CONDITION_NAMES)
    none = inp.rows(None, 3)
    assert none.shape == (3, 2 * k) and not none.any()
    part = inp.rows({"noise_std": math.e, "offset": -4.0}, 2)
    i_n, i_o = OMEGA_CONDITION_NAMES.index("noise_std"), OMEGA_CONDITION_NAMES.index("offset")
    assert part[0, i_n] == pytest.approx(1.0) and part[0, i_o] == -4.0  # ln for σ, the value for the offset
    assert part[0, k:].sum() == 2 and part[0, k + i_n] == 1 and part[0, k + i_o] == 1
    assert np.array_equal(part[0], part[1])
    # a network not told the radius (the radius probe) leaves a stated radius out
    probe = _inputs(RUN_CONDITION_NAMES)
    assert np.array_equal(probe.rows({"particle_radius": 20.0, "offset": -4.0}, 1),
                          probe.rows({"offset": -4.0}, 1))


@pytest.mark.parametrize("state, word", [({"gain": 0.0}, "gain"), ({"noise": 2.0}, "noise"),
                                         ({"imbalance": -1.0}, "imbalance"), ({"particle_radius": 0.0}, "radius")])
def test_a_state_with_an_unknown_or_impossible_condition_is_refused_by_name(state, word):
    with pytest.raises(ParameterError, match=word):
        _inputs().rows(state, 1)


def test_condition_inputs_refuse_bad_scales_and_foreign_tables():
    k = len(OMEGA_CONDITION_NAMES)
    with pytest.raises(ParameterError, match="positive"):
        ConditionInputs(OMEGA_CONDITION_NAMES, np.zeros(k), np.zeros(k))
    with pytest.raises(ParameterError, match="wobble"):
        ConditionInputs(("wobble",), np.zeros(1), np.ones(1))
    table = _inputs().to_card()
    assert ConditionInputs.from_card(json.loads(json.dumps(table))).width == 2 * k
    table["transforms"] = table["transforms"][::-1]
    with pytest.raises(ParameterError, match="not this version"):
        ConditionInputs.from_card(table)


def test_training_masks_mix_all_none_and_half():
    k = len(OMEGA_CONDITION_NAMES)
    m = training_masks(30_000, k, np.random.default_rng(4))
    told = m.sum(axis=1)
    # all told: a third, plus the partial rows that happen to tell all (2^-k of a third)
    assert np.mean(told == k) == pytest.approx(1 / 3 + 1 / 3 * 0.5**k, abs=0.01)
    assert np.mean(told == 0) == pytest.approx(1 / 3 + 1 / 3 * 0.5**k, abs=0.01)
    assert np.mean(m) == pytest.approx(0.5, abs=0.01)
    assert np.array_equal(m, training_masks(30_000, k, np.random.default_rng(4)))


def waist_set(n: int, rng: np.random.Generator) -> TrainingSet:
    """Transits whose burst lasts ∝ waist¹⁰ / Ω (the waist U(0.96, 1.04), 10 % of noise): a
    network told the waist reads Ω to 10 %, one not told it to 25 % (the waist's spread, 2.3 %,
    times 10, and the noise)."""
    omega = np.exp(rng.uniform(math.log(50.0), math.log(1040.0), n))
    cond = paper_lab_conditions(np.full(n, 20.0), rng)
    x = rng.normal(0.0, 1.0, (n, len(NAMES)))
    duration = 0.5 * cond["waist"] ** 10 / omega * np.exp(rng.normal(0, 0.1, n))
    for name in ("rect_time", "duration_10_90"):
        x[:, NAMES.index(name)] = duration
    x[:, NAMES.index("peak_snr")] = 100.0
    return TrainingSet(
        features=x, omega=omega, R=rng.uniform(100, 920, n), D=rng.uniform(300, 700, n),
        phi=rng.uniform(0.4, 1.2, n), burst=np.arange(n), reparam=np.zeros(n, dtype=np.int64),
        core_samples=np.full(n, 500), status=[""] * n, schema=SCHEMA.id, spec={"seed": 3, "omega_max": 1040.0},
        scene_hash=load_scene("paper-lab").content_hash(), scene=load_scene("paper-lab").to_dict(), conditions=cond,
    )


def told_model(ts: TrainingSet, directory, epochs: int, hidden: int):
    """A default network told the conditions, trained on ``ts`` and written with its card."""
    pytest.importorskip("torch")
    import onnx

    from angvel.instrument.regress.card import make_card, write_card
    from angvel.instrument.regress.train import train_model

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a 32-unit network: one thread is faster than two
    try:
        res = train_model(ts, "default", seed=1, max_epochs=epochs, patience=epochs, members=1, hidden=hidden,
                          batch=64, lr_schedule="cosine", conditions=True)
    finally:
        torch.set_num_threads(threads)
    path = directory / "told.onnx"
    onnx.save(res.onnx_model, path)
    write_card(make_card("told", ts, res.card, "test", "synthetic"), path)
    return res, path


@pytest.mark.slow
def test_a_model_told_the_waist_reads_omega_better_matches_torch_and_its_card_says_by_how_much(tmp_path):
    from angvel.instrument.regress.runtime import OmegaModel

    ts = waist_set(4000, np.random.default_rng(5))
    res, path = told_model(ts, tmp_path, 40, 32)  # 2000 steps: σ's dependence on the mask is learnt slowly
    v = res.card["conditions"]["validation"]
    # told everything it reads Ω far better than told nothing, and says so; both calibrated
    assert v["all"]["median_relative_sigma"] < 0.7 * v["none"]["median_relative_sigma"]
    assert v["all"]["median_abs_relative_error"] < 0.6 * v["none"]["median_abs_relative_error"]
    for case in ("all", "none"):
        assert 0.55 < v[case]["coverage"] < 0.8
    assert res.card["conditions"]["names"] == list(OMEGA_CONDITION_NAMES)
    # the exported graph is the torch network, told everything, nothing and part
    model = OmegaModel(path)
    assert model.conditions is not None
    x = ts.features[:200]
    state = {c: float(ts.conditions[c][0]) for c in OMEGA_CONDITION_NAMES}
    for st in (None, state, {"waist": 1.02}):
        extra = model.conditions.rows(st, x.shape[0])
        om, sd, r = model.predict_rows(x, st)
        t_om, t_sd, t_r = res.torch_predict(x, extra)
        np.testing.assert_allclose(om, t_om, rtol=1e-5)
        np.testing.assert_allclose(sd, t_sd, rtol=5e-4)  # float32 graph against float32 torch
    # told the first transit's own waist, its estimate is closer than told nothing
    told = model.estimate([x[:1]], state=state)[0]
    blind = model.estimate([x[:1]])[0]
    assert told.omega_std < blind.omega_std
    assert abs(told.omega / ts.omega[0] - 1) < 3 * told.omega_std / told.omega
    with pytest.raises(ParameterError, match="waist"):
        model.predict_rows(x, {"waist": float("nan")})


def test_a_told_model_whose_card_lacks_its_conditions_is_refused(tmp_path):
    import shutil

    from angvel.instrument.regress.runtime import OmegaModel

    _, path = told_model(waist_set(300, np.random.default_rng(7)), tmp_path, 1, 8)
    assert OmegaModel(path).conditions is not None
    dst = tmp_path / "broken.onnx"
    shutil.copy(path, dst)
    card = json.loads(path.with_suffix(".json").read_text())
    del card["conditions"]
    dst.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match="conditions"):
        OmegaModel(dst)


def test_training_told_conditions_needs_a_set_that_stores_them():
    pytest.importorskip("torch")
    from angvel.instrument.regress.train import train_model

    ts = waist_set(200, np.random.default_rng(6))
    with pytest.raises(DatasetError, match="paper network"):
        train_model(ts, "paper", conditions=True)
    old = TrainingSet(**{**ts.__dict__, "conditions": None})
    with pytest.raises(DatasetError, match="conditions"):
        train_model(old, "default", conditions=True)


def test_the_live_predictor_tells_the_model_what_the_runs_scene_fixes(tmp_path):
    from angvel.instrument.acquire.model import ModelPredictor
    from angvel.instrument.regress.runtime import OmegaModel, resolve_model

    ts = waist_set(300, np.random.default_rng(8))
    _, path = told_model(ts, tmp_path, 1, 8)
    pred = ModelPredictor(OmegaModel(path))
    assert pred.stated_conditions == {}  # before a scene is declared: nothing
    blind = pred.predict(ts.features[:4])
    paper = load_scene("paper")
    pred.check_scene(paper.content_hash(), paper.name, paper)
    assert pred.stated_conditions == declared_conditions(paper)
    told = pred.predict(ts.features[:4])
    assert not np.allclose(told["omega"], blind["omega"])  # the extra inputs reach the network
    pred.check_scene("", "paper-lab", load_scene("paper-lab"))
    assert pred.stated_conditions == {}
    np.testing.assert_allclose(pred.predict(ts.features[:4])["omega"], blind["omega"])
    plain = ModelPredictor(resolve_model("paper-ideal"))
    assert plain.stated_conditions is None  # a model not told conditions


def test_the_run_check_expects_a_told_noisy_runs_share_of_uncertain_estimates():
    from angvel.instrument.regress.runcheck import ModelExpectation, uncertain_by_noise_table, uncertain_rate_table

    rng = np.random.default_rng(9)
    n = 20_000
    snr = np.exp(rng.uniform(np.log(10.0), np.log(1000.0), n))
    noise = np.exp(rng.uniform(0.0, np.log(8.0), n))
    # at one peak SNR the noisier detector's bursts are the uncertain ones
    uncertain = rng.random(n) < np.where(noise > 4.0, 0.3, 0.02)
    blind = uncertain_rate_table(snr, rng.random(n) < 0.1)
    told = uncertain_by_noise_table(snr, noise, uncertain, blind["inner_edges"])
    assert len(told["rate_by_noise"]) == 5 and len(told["noise_inner_edges"]) == 4
    assert min(told["rate_by_noise"][-1]) > 0.25 and max(told["rate_by_noise"][0]) < 0.05
    sparse = uncertain_by_noise_table(snr[:60], noise[:60], uncertain[:60], blind["inner_edges"])
    assert None in sparse["rate_by_noise"][0]  # a cell of fewer than 10 bursts has no rate

    card = json.loads(bundled_card_text())
    card["uncertain_by_snr"] = blind
    card.setdefault("conditions", {"names": list(OMEGA_CONDITION_NAMES)})["uncertain_by_snr_told"] = told
    d = copy.deepcopy(load_scene("paper").to_dict())
    d["detector"]["noise_std"] = 6.0
    noisy = ModelExpectation.from_card(card, scene_from_dict(d))
    clean = ModelExpectation.from_card(card, load_scene("paper"))
    unstated = ModelExpectation.from_card(card, load_scene("paper-lab"))
    assert noisy.expected_uncertain(100.0) > 0.25  # the told rate of its noise, above the blind 10 %
    assert clean.expected_uncertain(100.0) == pytest.approx(unstated.expected_uncertain(100.0))  # the larger: blind
    assert unstated.expected_uncertain(100.0) == pytest.approx(0.1, abs=0.03)


def bundled_card_text() -> str:
    from angvel.instrument.regress.runtime import bundled_model_path

    return bundled_model_path("default").with_suffix(".json").read_text()
