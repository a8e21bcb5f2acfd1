"""Scene-specific models: training draws from a scene's flow, ``angvel model build`` (stages,
resume, bit for bit from its seed), the user model directory and ``angvel model list``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from angvel.instrument.errors import SceneError
from angvel.instrument.regress.build import BuildPlan
from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.regress.library import MODEL_DIR_ENV, list_models, named_model_path, user_model_dir
from angvel.instrument.sim.scene import load_scene, scene_from_dict
from angvel.instrument.sim.stream import FlowStream


def test_a_flow_scene_trains_over_only_what_it_lets_vary():
    """training.orbits = "flow": every training orbit is the flow's, its axis within 500 ± 20 px
    and π/4 ± 0.05 rad, its Ω over 100–800 rad/s; a measurement streams the flow's own values."""
    scene = load_scene("solid-body")
    s = FlowStream(scene, np.random.default_rng(0), n_transits=300, training_draws=True)
    s.read_to_end()
    a = np.array([(t.omega, t.R, t.D, t.phi) for t in s.truth])
    om, R, D, phi = a.T
    assert 480 <= D.min() and D.max() <= 520 and 0.735 <= phi.min() and phi.max() <= 0.836
    assert 100 <= om.min() and om.max() <= 800 and om.max() - om.min() > 500
    assert np.all(np.abs(R - D) <= 168.5)
    live = FlowStream(scene, np.random.default_rng(0), n_transits=20)
    live.read_to_end()
    assert {t.omega for t in live.truth} == {400.0} and {t.D for t in live.truth} == {500.0}


def test_training_draws_of_a_scene_of_orbits_ignore_a_flow_it_streams():
    """A scene that measures a flow but trains over ranges (the paper's way) trains on the ranges."""
    scene = load_scene("paper").with_flow({"kind": "solid-body", "omega": 400.0})
    s = FlowStream(scene, np.random.default_rng(0), n_transits=50, training_draws=True)
    s.read_to_end()
    assert len({t.omega for t in s.truth}) == 50 and len({t.D for t in s.truth}) == 50


def test_training_on_the_flow_needs_a_flow():
    d = load_scene("paper").to_dict()
    d["training"]["orbits"] = "flow"
    with pytest.raises(SceneError, match="training.orbits"):
        scene_from_dict(d)
    d["training"]["orbits"] = "sometimes"
    with pytest.raises(SceneError, match="training.orbits"):
        scene_from_dict(d)
    with pytest.raises(SceneError, match="orbits"):
        load_scene("solid-body").with_flow({"kind": "orbits"})


def test_the_paper_scene_keeps_its_hash_with_the_orbits_key():
    d = load_scene("paper").to_dict()
    assert "orbits" not in d["training"]
    d["training"]["orbits"] = "ranges"
    assert scene_from_dict(d).content_hash() == load_scene("paper").content_hash()


@pytest.mark.parametrize("kw, key", [({"n_bursts": 0}, "n_bursts"), ({"seed": -1}, "seed"),
                                     ({"out": "m.h5"}, "--out"), ({"max_epochs": 0}, "max_epochs")])
def test_a_bad_plan_names_the_value(tmp_path, kw, key):
    args = {"scene": "solid-body", "out": tmp_path / "m.onnx", **kw}
    with pytest.raises(DatasetError, match=key):
        BuildPlan(**args)


def test_user_model_directory_and_names(tmp_path, monkeypatch):
    monkeypatch.setenv(MODEL_DIR_ENV, str(tmp_path))
    assert user_model_dir() == tmp_path
    assert named_model_path("mine") is None
    (tmp_path / "mine.onnx").write_bytes(b"not a model")
    assert named_model_path("mine") is None  # no card: not a model
    (tmp_path / "mine.json").write_text("{broken")
    assert named_model_path("mine") == tmp_path / "mine.onnx"
    assert named_model_path("../mine") is None and named_model_path("mine.onnx") is None
    entries = {e.name: e for e in list_models()}
    assert {"default", "paper-ideal", "paper-mlp", "mine"} <= set(entries)
    assert entries["mine"].where == "user" and "card unreadable" in entries["mine"].problem


@pytest.mark.slow
def test_model_build_makes_a_model_resumes_and_is_bit_for_bit(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torch")
    from angvel.instrument.cli import main as angvel

    monkeypatch.setenv(MODEL_DIR_ENV, str(tmp_path / "models"))
    args = ["model", "build", "--scene", "solid-body", "--n-bursts", "300", "--eval-bursts", "250", "--seed", "3",
            "--hidden", "16", "--max-epochs", "3", "--patience", "2", "--scheduler", "processes", "--workers", "1",
            "--name", "my-solid", "--quiet"]
    assert angvel(args) == 0
    out = tmp_path / "models" / "my-solid.onnx"
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["name"] == "my-solid" and card["scene"]["name"] == "solid-body"
    assert card["envelope"]["ranges"]["D"] == [480.0, 520.0]
    assert card["metrics"]["heldout"]["n_bursts"] == 250 and card["metrics"]["trusted"]["bins"]
    assert set(card["build"]["stage_seconds"]) == {"dataset", "training", "held-out", "evaluation"}
    first = out.read_bytes()
    text = capsys.readouterr().out
    assert "model my-solid" in text and "angvel measure --model my-solid" in text

    # a second run reuses every stage and writes the same model
    assert angvel(args) == 0
    card2 = json.loads(out.with_suffix(".json").read_text())
    assert "training" not in card2["build"]["stage_seconds"] and out.read_bytes() == first

    # the same plan elsewhere, from nothing: the same bytes
    other = tmp_path / "again" / "my-solid.onnx"
    assert angvel([*args, "--out", str(other)]) == 0
    assert other.read_bytes() == first

    # the user's model is found by name
    assert named_model_path("my-solid") == out
    assert {"my-solid", "solid-body"} <= {e.name for e in list_models()}
