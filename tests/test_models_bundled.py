"""The models shipped in models/ load with onnxruntime alone and carry their cards."""

from __future__ import annotations

import json

import numpy as np
import pytest

from angvel.instrument.cli import main
from angvel.instrument.regress.runtime import OmegaModel, bundled_model_path
from angvel.instrument.signal.features import FeatureSchema


@pytest.mark.parametrize("name", ["default", "paper-ideal", "paper-mlp"])
def test_bundled_models_load_and_carry_their_card(name, paper_scene):
    model = OmegaModel(bundled_model_path(name))
    schema = FeatureSchema.from_id(model.card["schema"])
    assert schema.slots == 8 and model.n_features == len(schema)
    assert model.card["name"] == name
    assert model.check_scene(paper_scene).inside  # every bundled model serves the paper scene
    card = model.card
    assert card["command"].startswith("angvel train")
    assert card["metrics"], "the bundled model's card holds its evaluation metrics"
    assert "software" in card and "dataset" in card


def test_the_solid_body_model_serves_its_scene_only():
    """The scene-specific model: built by ``angvel model build`` for the solid-body scene, it
    accepts that scene and flags the paper scene's wider orbits as outside its envelope."""
    from angvel.instrument.sim.scene import load_scene

    model = OmegaModel(bundled_model_path("solid-body"))
    assert model.card["name"] == "solid-body" and model.card["command"].startswith("angvel model build")
    assert model.check_scene(load_scene("solid-body")).inside
    verdict = model.check_scene(load_scene("paper"))
    assert not verdict.inside and any(o.startswith("D ") for o in verdict.outside)
    assert model.card["metrics"]["trusted"]["bins"] and model.card["build"]["stage_seconds"]


def test_analyze_fills_omega_with_the_default_model(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    assert main(["simulate", "stream", "--n-bursts", "10", "--seed", "9", "--out", str(sig)]) == 0
    out = tmp_path / "r.jsonl"
    assert main(["analyze", str(sig), "--out", str(out)]) == 0
    recs = [json.loads(l) for l in out.read_text().splitlines()]
    accepted = [r for r in recs if r["accepted"]]
    assert accepted
    for r in accepted:
        assert r["omega"] > 0 and r["omega_std"] > 0 and r["R"] > 0 and isinstance(r["flags"], list)
    assert "Student-t" in capsys.readouterr().out


def test_model_for_another_scene_is_refused(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    np.save(sig, np.zeros(1000))
    rc = main(["analyze", str(sig), "--fs", "200000", "--out", str(tmp_path / "r.jsonl")])
    assert rc == 2
    assert "another probe or rate" in (err := capsys.readouterr().err) and "fs is 200000.0" in err


def test_a_preset_the_model_was_not_trained_on_is_refused(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    main(["simulate", "stream", "--n-bursts", "2", "--seed", "9", "--out", str(sig)])
    rc = main(["analyze", str(sig), "--preset", "balanced", "--out", str(tmp_path / "r.jsonl")])
    assert rc == 2
    assert "trained on features of fitter preset 'fast'" in capsys.readouterr().err


def test_the_1ms_model_is_paper_ideal_rescaled_in_time():
    """``paper-1ms``: the bundled ``paper-ideal`` rescaled by ``angvel model timescale`` (its
    card names the source by SHA-256) and evaluated on its own scene's held-out transits."""
    import hashlib

    from angvel.instrument.regress.errors import ModelMismatchError
    from angvel.instrument.sim.scene import load_scene

    model = OmegaModel(bundled_model_path("paper-1ms"))
    card = model.card
    src = bundled_model_path("paper-ideal")
    assert card["derived_from"]["name"] == "paper-ideal" and card["derived_from"]["time_scale"] == 10.0
    assert card["derived_from"]["sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert card["command"].startswith("angvel model timescale")
    assert model.check_scene(load_scene("paper-1ms")).inside
    with pytest.raises(ModelMismatchError):
        model.check_scene(load_scene("paper"))
    assert card["metrics"]["heldout"]["n_bursts"] == 3000 and card["metrics"]["trusted"]["bins"]
