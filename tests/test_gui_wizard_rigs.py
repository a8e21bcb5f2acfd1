"""The validation wizard on rigs with Qt windows (pytest-qt, offscreen screens): a grid on the
Qt-SLM + video-display rig of simulated devices (docs/rigs/simulated-devices.toml) runs from
the device thread while the GUI thread shows the frames, is stopped mid-grid and saved as a
partial report, with the event loop's gaps measured; the wizard opened from a rig file's window
takes that window's Qt SLM over and shows the hologram on its screen."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

# Offscreen screens (tests/rig_helpers.OFFSCREEN_SCREENS), set before Qt is imported.
from rig_helpers import use_offscreen_screens  # noqa: E402

_CONFIG = use_offscreen_screens()

pytest.importorskip("PySide6")
pytest.importorskip("pyqtgraph")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QWizard  # noqa: E402

from angvel.drivers.dmd.base import DmdState  # noqa: E402
from angvel.gui.devices import CONNECTED, DISCONNECTED  # noqa: E402
from angvel.gui.main_window import MainWindow  # noqa: E402
from angvel.gui.responsiveness import GapMeter  # noqa: E402
from angvel.gui.wizard import ValidationWizard  # noqa: E402
from angvel.gui.wizard.grid_fields import GridFields, RangeSpec  # noqa: E402
from angvel.instrument.acquire.rig import load_rig, rig_from_dict  # noqa: E402
from rig_helpers import require_screens  # noqa: E402

RIGS = Path(__file__).resolve().parents[1] / "docs" / "rigs"
STEP_MS = 60_000
#: 2 D × 2 Ω at 20 Hz (the rig of simulated devices' rate: three VSYNCs per frame), the DAQ at
#: 20 kS/s: 2–2.6 s of video per point.
FOUR_AT_20 = GridFields(1200.0, 0.0, RangeSpec(1150.0, 1305.0, 2), RangeSpec(1000.0, 1300.0, 2), frame_rate_hz=20.0,
                        daq_rate_hz=20_000.0)
ONE = GridFields(1200.0, 0.0, RangeSpec(1250.0, 1250.0, 1), RangeSpec(654.0, 654.0, 1))


@pytest.fixture
def screens(qapp):
    return require_screens(("SLM", "DMD"))


def _next_enabled(w) -> bool:
    return w.button(QWizard.WizardButton.NextButton).isEnabled()


def _close(qtbot, w):
    """Close the wizard the way its window does, and wait in the event loop (not in a join:
    closing a rig with Qt windows needs the GUI thread) until its threads have ended."""
    w.shutdown()
    qtbot.waitUntil(lambda: not w.state.device.alive and not w.state.compute.alive, timeout=STEP_MS)


def _to_run_page(qtbot, w, fields):
    setup = w.setup_page
    setup.connect_devices()
    qtbot.waitUntil(lambda: setup.isComplete() or setup.message.is_error, timeout=STEP_MS)
    assert setup.isComplete(), setup.message.text()
    w.next()
    w.grid_page.set_fields(fields)
    qtbot.waitUntil(lambda: not w.grid_page.checking, timeout=STEP_MS)
    assert w.grid_page.isComplete(), w.grid_page.message.text()
    w.next()
    qtbot.waitUntil(lambda: w.preview_page.preview is not None, timeout=STEP_MS)
    w.next()
    assert w.currentId() == ValidationWizard.RUN
    return w.run_page


def test_a_grid_on_a_qt_slm_and_video_display_rig_stops_mid_grid_into_a_partial_report(qtbot, screens, tmp_path):
    config = load_rig(RIGS / "simulated-devices.toml")
    config = replace(config, slm=replace(config.slm, settle_s=0.0), analysis=replace(config.analysis, model="none"))
    w = ValidationWizard(rig=config, out_dir=tmp_path / "out")
    qtbot.addWidget(w)
    w.show()
    try:
        run = _to_run_page(qtbot, w, FOUR_AT_20)
        rows = {w.setup_page.devices.item(r, 0).text(): w.setup_page.devices.item(r, 1).text() for r in range(3)}
        assert "qt screen 'SLM'" in rows["SLM"] and "screen 'DMD'" in rows["DMD"] and "SIM-DAQ-1" in rows["DAQ"]
        rig = w.state.rig
        port, frames_before = rig.port, rig.port.frames_shown

        meter = GapMeter()
        meter.start()
        run.start()
        qtbot.waitUntil(lambda: run.progress.value() >= 1, timeout=STEP_MS)
        with qtbot.waitSignal(run.run_finished, timeout=STEP_MS):
            run.stop_button.click()  # mid-grid: the point being recorded ends, the rest is not run
        meter.stop()
        gaps = meter.summary()
        outcome = w.state.outcome
        assert outcome.cancelled and not outcome.complete and outcome.n_planned == 4
        done = len(outcome.runs)
        assert 1 <= done < 4
        # the frames went to the video port's screen, the hologram to the SLM's, the DMD is fine
        assert port.frames_shown - frames_before >= sum(r.n_frames for r in outcome.runs)
        assert rig.dmd.state is not DmdState.FAILED and not w.state.device.busy
        hologram = w.state.rig.slm.read_back()
        assert outcome.partial is not None and hologram.shape == (768, 1024) and int(hologram.max()) > 0
        worst = sorted(g for _, g in meter.gaps)[-3:]
        print(f"\nQt SLM + video display rig: {done} of 4 points, then stopped; event-loop gaps p50 "
              f"{gaps['p50_ms']:.1f} ms, p99 {gaps['p99_ms']:.1f} ms, max {gaps['max_ms']:.1f} ms, "
              f"{gaps['stalls']} of {gaps['ticks']} ticks over 50 ms (worst {[round(1e3 * g, 1) for g in worst]} ms)")
        assert gaps["max_ms"] < 200.0

        w.next()
        results = w.results_page
        assert "INCOMPLETE" in results.verdict.text() and not results.save_button.isEnabled()
        assert results.save_partial_button.isEnabled()
        out = tmp_path / "partial"
        results.out_dir.setText(str(out))
        with qtbot.waitSignal(results.save_finished, timeout=STEP_MS):
            results.save_partial_button.click()
        assert not results.message.is_error, results.message.text()
        report = json.loads((out / "report.json").read_text())
        assert report["partial"] is True and report["passed"] is None
        assert (report["n_runs_done"], report["n_runs_planned"], report["n_runs"]) == (done, 4, done)
        assert report["stopped"] == "stopped by the user" and report["verdict"].startswith(f"INCOMPLETE: {done} of 4")
        assert len(report["runs"]) == done and len(report["points_not_run"]) == 4 - done
        made = {(r["D"], r["omega"]) for r in report["runs"]}
        left = {(p["D"], p["omega"]) for p in report["points_not_run"]}
        assert not made & left and len(made | left) == 4
        assert report["rig"]["rig"] == "simulated devices" and report["hologram"]["slm"] == "SDE1024"
        assert not (out / "figure.png").exists()
        bursts = np.load(out / "bursts.npz")
        assert np.array_equal(bursts["correlation"], outcome.correlations)
        assert np.array_equal(bursts[f"measured_{done - 1:03d}"], outcome.runs[-1].measured)
    finally:
        _close(qtbot, w)
    assert not port.is_open  # the rig was closed with the wizard


def test_the_wizard_of_a_rig_window_with_a_qt_slm_takes_the_windows_slm_over(qtbot, screens, tmp_path):
    rig = rig_from_dict({
        "rig": {"name": "Qt SLM bench", "imperfections": "default"},
        "daq": {"driver": "sim-serial", "options": {"paced": False}},
        "slm": {"kind": "qt", "model": "SDE1024", "screen": "SLM", "settle_s": 0.0},
        "dmd": {"kind": "simulated"},
        "analysis": {"model": "none"},
    })
    win = MainWindow(rig, virtual=False, settings=QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat))
    win.show()
    wizards = []
    win.wizardOpened.connect(wizards.append)
    try:
        win.connect_device("SLM")
        qtbot.waitUntil(lambda: win.device_panel.state_of("SLM") == CONNECTED, timeout=STEP_MS)
        assert win.open_wizard() is None  # the window's SLM window closes first
        qtbot.waitUntil(lambda: bool(wizards), timeout=STEP_MS)
        assert win.device_panel.state_of("SLM") == DISCONNECTED
        w = wizards[0]
        assert w.state.config is rig  # the window's rig file
        run = _to_run_page(qtbot, w, ONE)
        assert "shown on the SDE1024 on screen 'SLM'" in w.setup_page.devices.item(0, 1).text()
        with qtbot.waitSignal(run.run_finished, timeout=STEP_MS):
            run.start()
        outcome = w.state.outcome
        assert outcome.complete and outcome.result.mean > 0.99  # the virtual bench: measured ≈ simulated
        bench = w.state.rig
        assert np.array_equal(bench.real_slm.read_back(), bench.slm.frame)  # the screen shows the bench's hologram
        assert _next_enabled(w)
        _close(qtbot, w)
    finally:
        win.close()
        qtbot.waitUntil(lambda: win.closed, timeout=STEP_MS)
