"""Every result names the model by name and content hash (issue 11: "Every result (JSON,
recordings, GUI) names the model by name and content hash"): the hash is the SHA-256 of the
model's .onnx file, and each output is read back here — ``angvel measure --json`` and its
summary, the HDF5 recording's attributes and config, the daemon's status file, ``angvel
analyze`` of a recording and of a signal file, and ``angvel evaluate``'s reports (Fig. 5 and
panel)."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from angvel.instrument.acquire.recording import open_recording
from rig_helpers import wait_for_running_daemon
from angvel.instrument.cli import main as angvel
from angvel.instrument.regress.runtime import OmegaModel, bundled_model_path, resolve_model

DEADLINE_S = 120.0  # generous: a loaded 2-core machine


def sha256_of(name: str) -> str:
    """The SHA-256 of a bundled model's .onnx file, computed here from its bytes."""
    return hashlib.sha256(bundled_model_path(name).read_bytes()).hexdigest()


def live_command(*args: str, cwd: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "angvel.instrument.acquire.commands", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.parametrize("name", ["default", "paper-mlp"])
def test_a_models_identity_is_its_cards_name_and_the_sha256_of_its_onnx_file(name, tmp_path):
    model = resolve_model(name)
    assert model.identity == {"name": name, "sha256": sha256_of(name)}
    assert len(model.identity["sha256"]) == 64
    # a copy under another file name, its card renamed: the card's name, the same bytes' hash
    copy = tmp_path / "mine.onnx"
    shutil.copyfile(bundled_model_path(name), copy)
    card = json.loads(bundled_model_path(name).with_suffix(".json").read_text())
    copy.with_suffix(".json").write_text(json.dumps({**card, "name": "mine"}))
    assert OmegaModel(copy).identity == {"name": "mine", "sha256": sha256_of(name)}
    other = "paper-mlp" if name == "default" else "default"
    assert sha256_of(other) != sha256_of(name)


def test_measure_its_json_summary_the_recording_and_its_offline_analysis_name_the_model(tmp_path):
    record, summary = tmp_path / "m.h5", tmp_path / "summary.json"
    proc = live_command("measure", "--duration", "3", "--record", str(record), "--json", str(summary), cwd=tmp_path)
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, out + err
    want = sha256_of("default")
    assert f"model default (sha256 {want})" in out  # the printed summary
    s = json.loads(summary.read_text())
    assert s["model"] == "default" and s["model_sha256"] == want
    assert s["exit_status"] == 0 and s["bursts"] > 0 and s["truth"]["transits"] > 0
    assert [Path(f).name for f in s["recording"]["files"]] == ["m.h5"]

    with open_recording(record) as rec:
        assert rec.metadata["model"] == "default"
        assert rec.metadata["model_name"] == "default" and rec.metadata["model_sha256"] == want
        assert rec.config["model_identity"] == {"name": "default", "sha256": want}
    with h5py.File(record, "r", libver="latest", swmr=True) as h5:  # as a plain HDF5 reader sees it
        (group,) = h5.values()
        assert group.attrs["model_name"] == "default" and group.attrs["model_sha256"] == want

    # offline: every line names the model that made its estimates, the recorded or another
    for spec, name in (("default", "default"), ("paper-mlp", "paper-mlp")):
        lines_file = tmp_path / f"{spec}.jsonl"
        assert angvel(["analyze", str(record), "--model", spec, "--out", str(lines_file), "--quiet"]) == 0
        lines = [json.loads(line) for line in lines_file.read_text().splitlines()]
        assert lines and all(r["model"] == name and r["model_sha256"] == sha256_of(name) for r in lines)
        assert any(r["omega"] is not None for r in lines)
    none_file = tmp_path / "none.jsonl"
    assert angvel(["analyze", str(record), "--model", "none", "--out", str(none_file), "--quiet"]) == 0
    lines = [json.loads(line) for line in none_file.read_text().splitlines()]
    assert lines and all(r["model"] is None and r["model_sha256"] is None for r in lines)


def test_the_daemons_status_file_names_the_model(tmp_path):
    status = tmp_path / "status.json"
    proc = live_command("daemon", "--status-file", str(status), "--model", "paper-mlp", cwd=tmp_path)
    try:
        st = wait_for_running_daemon(proc, status, DEADLINE_S)
        assert st is not None and st["state"] == "running", st
        assert st["model"] == "paper-mlp" and st["model_sha256"] == sha256_of("paper-mlp")
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    final = json.loads(status.read_text())
    assert final["state"] == "stopped" and final["model_sha256"] == sha256_of("paper-mlp")


def test_analyze_of_a_signal_file_names_the_model(tmp_path, capsys):
    sig = tmp_path / "s.npy"
    assert angvel(["simulate", "stream", "--n-bursts", "6", "--seed", "4", "--out", str(sig)]) == 0
    out = tmp_path / "r.jsonl"
    assert angvel(["analyze", str(sig), "--model", "default", "--out", str(out)]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == 6
    assert all(r["model"] == "default" and r["model_sha256"] == sha256_of("default") for r in lines)
    assert angvel(["analyze", str(sig), "--model", "none", "--out", str(out)]) == 0
    assert all(json.loads(line)["model_sha256"] is None for line in out.read_text().splitlines())


@pytest.mark.slow
def test_evaluate_reports_name_the_model(tmp_path, capsys):
    from angvel.instrument.regress.panel import evaluate_panel, load_panel, write_panel

    want = sha256_of("default")
    out = tmp_path / "eval"
    assert angvel(["evaluate", "--model", "default", "--n-bursts", "24", "--seed", "9001", "--workers", "1",
                   "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["model"] == "default" and report["model_sha256"] == want

    panel_file = tmp_path / "p.toml"
    panel_file.write_text('base = "paper"\n[[scene]]\nname = "nominal"\n')
    panel = evaluate_panel([resolve_model("default")], load_panel(panel_file), seed=9001, n_bursts=24,
                           cache_dir=tmp_path / "cache", workers=1, log=lambda s: None)
    pj, _ = write_panel(panel, tmp_path / "panel")
    rows = json.loads(pj.read_text())["rows"]
    assert [(r["model"], r["model_sha256"]) for r in rows] == [("default", want)]
