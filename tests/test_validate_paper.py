"""``angvel validate --bench virtual --grid paper``: all 70 runs of the paper's grid on the
virtual bench, in simulated time. With the default imperfections the mean correlation passes
0.90; with none it reaches 0.99; a deliberately wrong hologram (l = 3 shown, l = 4 simulated)
fails — the comparison can fail."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from angvel.instrument.optics.hologram_png import decode_png_gray8


def _validate(tmp_path, *extra):
    from angvel.instrument.validate.commands import add_subcommands

    parser = argparse.ArgumentParser(prog="angvel")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["validate", "--bench", "virtual", "--grid", "paper", "--quiet", "--out", str(tmp_path), *extra])
    status = args.func(args)
    report = json.loads((tmp_path / "report.json").read_text())
    return status, report


@pytest.mark.slow
def test_paper_grid_passes_with_the_default_imperfections(tmp_path):
    status, report = _validate(tmp_path)
    assert report["n_runs"] == 70 and len(report["runs"]) == 70
    corr = np.array([r["correlation"] for r in report["runs"]])
    assert report["mean"] == pytest.approx(corr.mean()) and report["std"] == pytest.approx(corr.std())
    assert report["mean"] >= 0.90 and report["passed"] and status == 0
    assert report["rig"]["imperfections"]["slm_bit_depth"] == 8
    assert all(r["lost_samples"] == 0 for r in report["runs"])
    image, _ = decode_png_gray8((tmp_path / "figure.png").read_bytes())
    assert image.ndim == 2 and image.min() < 50 and image.max() == 255


@pytest.mark.slow
def test_paper_grid_reaches_099_without_imperfections(tmp_path):
    status, report = _validate(tmp_path, "--imperfections", "none")
    assert report["mean"] >= 0.99 and status == 0
    assert min(r["correlation"] for r in report["runs"]) >= 0.99


@pytest.mark.slow
def test_a_wrong_hologram_fails_the_validation(tmp_path):
    status, report = _validate(tmp_path, "--hologram-l", "3")
    assert report["hologram"]["l"] == "3"
    assert report["mean"] < 0.90 and not report["passed"] and status == 1
