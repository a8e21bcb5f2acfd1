"""``angvel analyze`` on simulated signals."""

from __future__ import annotations

import json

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
