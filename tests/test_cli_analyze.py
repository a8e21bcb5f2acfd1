"""``angvel analyze`` on simulated signals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from angvel.instrument.cli import main


def test_analyze_a_simulated_stream(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    assert main(["simulate", "stream", "--n-bursts", "12", "--seed", "4", "--out", str(sig)]) == 0
    out = tmp_path / "r.jsonl"
    assert main(["analyze", str(sig), "--fs", "100000", "--preset", "fast", "--model", "none", "--out", str(out)]) == 0
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert len(lines) == 12
    for rec in lines:
        for key in ("start", "stop", "accepted", "reason", "n_gaussians", "r2", "features", "schema"):
            assert key in rec
        assert rec["stop"] > rec["start"]
        if rec["accepted"]:
            assert len(rec["features"]) == 29 and rec["r2"] > 0.9
    summary = capsys.readouterr().out
    assert "12 bursts" in summary and "accepted" in summary


def test_analyze_reads_fs_from_the_sidecar(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    main(["simulate", "stream", "--n-bursts", "3", "--seed", "1", "--out", str(sig)])
    assert main(["analyze", str(sig), "--model", "none", "--out", str(tmp_path / "r.jsonl")]) == 0


def test_analyze_signal_without_bursts(tmp_path, capsys):
    sig = tmp_path / "noise.npy"
    np.save(sig, np.random.default_rng(0).normal(0, 2.0, 200_000))
    out = tmp_path / "r.jsonl"
    assert main(["analyze", str(sig), "--fs", "1e5", "--model", "none", "--out", str(out)]) == 0
    assert out.read_text() == ""
    assert "0 bursts" in capsys.readouterr().out


@pytest.mark.parametrize(
    "fs,arr,match",
    [("0", np.zeros(10), "fs must be"), ("nan", np.zeros(10), "finite"), ("1e5", np.zeros((3, 3)), "1-D")],
)
def test_analyze_bad_input(tmp_path, capsys, fs, arr, match):
    sig = tmp_path / "x.npy"
    np.save(sig, arr)
    try:
        rc = main(["analyze", str(sig), "--fs", fs, "--model", "none", "--out", str(tmp_path / "r.jsonl")])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert match in capsys.readouterr().err


def test_analyze_help_lists_presets(capsys):
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    out = capsys.readouterr().out
    for name in ("fast", "balanced", "accurate"):
        assert name in out


def _estimates(path):
    return [r for r in (json.loads(l) for l in path.read_text().splitlines()) if r.get("omega") is not None]


@pytest.mark.slow
def test_the_old_failure_noise_six_is_flagged_not_confidently_wrong(tmp_path, capsys):
    """σ = 6 through the exact-paper-scene model (``paper-ideal``, the bundled default then) used to
    give confident estimates 51 % too high; the run-level check now sees the noise and flags every
    estimate of the run, the first ones too. The paper-lab ``default`` was trained over σ = 1–8:
    the same run is inside its envelope and is not flagged as a run."""
    for sigma in ("6", "2"):
        sig = tmp_path / f"s{sigma}.npy"
        assert main(["simulate", "stream", "--n-bursts", "80", "--seed", "5", "--noise-std", sigma, "--out", str(sig)]) == 0
        assert main(["analyze", str(sig), "--model", "paper-ideal", "--out", str(tmp_path / f"r{sigma}.jsonl")]) == 0
    err = capsys.readouterr().err
    noisy, nominal = _estimates(tmp_path / "r6.jsonl"), _estimates(tmp_path / "r2.jsonl")
    assert len(noisy) > 60 and all("run unlike the model's scene" in r["flags"] for r in noisy)
    assert "noise σ" in err and "3.0 × the top of the model's range" in err
    # the model's own scene: no run warning, most estimates unflagged
    assert not any("run unlike the model's scene" in r["flags"] for r in nominal)
    assert sum(not r["flags"] for r in nominal) > 0.8 * len(nominal)
    assert main(["analyze", str(tmp_path / "s6.npy"), "--model", "default", "--out", str(tmp_path / "d6.jsonl")]) == 0
    lab = _estimates(tmp_path / "d6.jsonl")
    assert "does not look like the scene" not in capsys.readouterr().err
    assert not any("run unlike the model's scene" in r["flags"] for r in lab)
    assert sum(not r["flags"] for r in lab) > 0.7 * len(lab)


def test_a_declared_scene_outside_the_envelope_flags_every_estimate(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    assert main(["simulate", "stream", "--n-bursts", "8", "--seed", "2", "--out", str(sig)]) == 0
    assert main(["analyze", str(sig), "--scene", "paper-lab", "--model", "paper-ideal", "--out", str(tmp_path / "r.jsonl")]) == 0
    est = _estimates(tmp_path / "r.jsonl")
    assert est and all("scene outside the model's envelope" in r["flags"] for r in est)
    assert "outside the model's envelope" in capsys.readouterr().err


def test_a_beam_of_another_l_is_refused(tmp_path, capsys):
    scene = tmp_path / "l3.toml"
    text = (Path(__file__).resolve().parents[1] / "instrument" / "sim" / "scenes" / "paper.toml").read_text()
    scene.write_text(text.replace("l = 4", "l = 3").replace('name = "paper"', 'name = "l3"'))
    sig = tmp_path / "s.npy"
    assert main(["simulate", "stream", "--scene", str(scene), "--n-bursts", "3", "--seed", "2", "--out", str(sig)]) == 0
    assert main(["analyze", str(sig), "--scene", str(scene), "--out", str(tmp_path / "r.jsonl")]) != 0
    assert "l is 3, the model's is 4" in capsys.readouterr().err
