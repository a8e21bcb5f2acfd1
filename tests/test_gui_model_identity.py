"""The lab window names the Ω model by name and content hash (issue 11: "Every result (JSON,
recordings, GUI) names the model by name and content hash"): the statistics panel's ``model``
row shows ``<name> (sha256 <first 12 hex>)`` of the run's model, with the whole SHA-256 in its
tooltip, while the run goes and after it ends; the hash is computed here from the model's
.onnx file. The row is an elided label: too narrow, it ends in "…" and keeps its tooltip
(pytest-qt, offscreen, the virtual bench)."""

from __future__ import annotations

import hashlib
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyqtgraph")

from PySide6.QtCore import QSettings  # noqa: E402

from angvel.gui.main_window import MainWindow  # noqa: E402
from angvel.gui.panels.stats import HASH_SHOWN, NO_MODEL, NO_RUN_YET, StatsPanel, model_row  # noqa: E402
from angvel.instrument.acquire.rig import virtual_bench  # noqa: E402
from angvel.instrument.regress.runtime import bundled_model_path  # noqa: E402

STEP_MS = 60_000  # generous: a loaded 2-core machine


def file_sha256(name: str) -> str:
    """The SHA-256 of a bundled model's .onnx file, from its bytes."""
    return hashlib.sha256(bundled_model_path(name).read_bytes()).hexdigest()


def status_of(model: str | None, sha256: str | None) -> dict:
    """A status snapshot as :meth:`LiveSession.status` has it, idle, naming ``model``."""
    return {
        "state": "running", "elapsed_s": 1.0, "model": model, "model_sha256": sha256,
        "daq": {"samples": 0, "sample_rate_hz": 0.0, "fs_hz": 100_000.0},
        "processing": None, "overruns": 0, "lost_samples": 0, "recorder": None,
        "rates": {"bursts_per_s": 0.0},
    }


def test_the_model_row_is_the_name_and_the_first_hex_digits_the_tooltip_the_whole_hash():
    digest = file_sha256("paper-mlp")
    text, tip = model_row(status_of("paper-mlp", digest))
    assert HASH_SHOWN == 12
    assert text == f"paper-mlp (sha256 {digest[:12]})"
    assert tip == f"Ω model paper-mlp\nSHA-256 {digest}"
    assert model_row(status_of(None, None)) == (NO_MODEL, "")  # model "none"
    text, tip = model_row(status_of("mine", None))
    assert text == "mine (no content hash)" and "no SHA-256" in tip


def test_a_narrow_model_row_ends_in_an_ellipsis_and_keeps_the_whole_hash_in_its_tooltip(qtbot):
    panel = StatsPanel()
    qtbot.addWidget(panel)
    row = panel.model
    assert row.text() == NO_RUN_YET
    height = row.sizeHint().height()
    digest = file_sha256("default")
    name = "a model with a long card name, trained on the paper scene at 100 kHz"
    panel.set_status(status_of(name, digest))
    full = f"{name} (sha256 {digest[:12]})"
    row.resize(row.fontMetrics().horizontalAdvance(full) // 2, height)
    lines = row.shown_lines()
    assert len(lines) == 1 and lines[0].endswith("…") and row.is_elided()
    assert row.toolTip() == f"Ω model {name}\nSHA-256 {digest}"  # the whole hash, though elided
    row.resize(row.fontMetrics().horizontalAdvance(full) + 10, height)
    assert row.shown_lines() == [full] and not row.is_elided()
    assert row.sizeHint().height() == height  # one line, whatever the text


@pytest.mark.slow
def test_a_run_on_the_virtual_bench_shows_its_models_name_and_hash_during_and_after(qtbot, tmp_path):
    settings = QSettings(str(tmp_path / "angvel-gui.ini"), QSettings.Format.IniFormat)
    win = MainWindow(virtual_bench(seed=1), settings=settings)
    win.controls.data_dir = tmp_path
    win.show()
    try:
        row = win.stats.model
        assert row.text() == NO_RUN_YET
        for name in ("default", "paper-mlp"):  # the row follows the run's model
            digest = file_sha256(name)
            want = f"{name} (sha256 {digest[:12]})"
            win.controls.model.setCurrentText(name)
            win.start()
            qtbot.waitUntil(lambda: win.run_state in ("running", "failed"), timeout=STEP_MS)
            assert win.run_state == "running", win.last_error
            qtbot.waitUntil(lambda: win.stats.last_status is not None
                            and win.stats.last_status["state"] == "running"
                            and win.stats.last_status["daq"]["samples"] > 50_000, timeout=STEP_MS)
            assert row.text() == want  # during the run
            assert row.toolTip() == f"Ω model {name}\nSHA-256 {digest}"
            assert row.shown_lines() == [want]  # the dock is wide enough: nothing elided
            win.stop()
            qtbot.waitUntil(lambda: win.run_state in ("stopped", "failed"), timeout=STEP_MS)
            assert win.last_stop is not None and win.last_stop["ok"], win.last_stop
            assert win.last_stop["status"]["model_sha256"] == digest
            qtbot.wait(300)  # later status snapshots, if any, change nothing
            assert row.text() == want and digest in row.toolTip()  # after the run
    finally:
        win.close()
        qtbot.waitUntil(lambda: win.closed, timeout=STEP_MS)


@pytest.mark.slow
def test_the_screenshot_routine_saves_the_window_and_the_slm_tab_with_the_hologram_verified(qapp, tmp_path, capsys):
    import argparse

    from PySide6.QtCore import QTimer
    from PySide6.QtGui import QImage

    from angvel.gui.app import run_gui

    main, slm = tmp_path / "shots" / "main.png", tmp_path / "shots" / "slm.png"
    args = argparse.Namespace(rig=None, bench=None, screenshot=main, slm_screenshot=slm, after=1.0,
                              wizard_screenshots=None, seed=0)
    hung = {"quit": False}

    def guard() -> None:  # the routine never ended: end the event loop and fail, not hang
        hung["quit"] = True
        qapp.quit()

    timer = QTimer()
    timer.setSingleShot(True)
    timer.timeout.connect(guard)
    timer.start(3 * STEP_MS)
    code = run_gui(args)
    timer.stop()
    out = capsys.readouterr()
    assert not hung["quit"], out.out + out.err
    assert code == 0, out.err
    assert "SLM panel: ✓ match: all 786432 pixels as meant" in out.out
    window, tab = QImage(str(main)), QImage(str(slm))
    assert (window.width(), window.height()) == (1600, 1000)
    # the SLM dock and its tab bar: narrower than the window, taller than the panel's thumbnail
    assert 300 < tab.width() < window.width() and 768 // 4 < tab.height() < window.height()
