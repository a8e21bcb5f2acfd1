"""The DMD validation wizard (gui/wizard) on the virtual bench, offscreen: the paper grid end
to end with the same numbers as angvel.instrument.validate run directly, cancel mid-run, bad grids
and absent devices shown on the page (Next disabled, no crash), the report files, the
screenshots of every page."""

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


import json
import time
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyqtgraph")
pytest.importorskip("pytestqt")

from PySide6.QtCore import Qt, QTimer  # noqa: E402
from PySide6.QtWidgets import QWizard  # noqa: E402

from angvel.drivers.dmd.base import DmdState  # noqa: E402
from angvel.instrument.optics.hologram_png import decode_png_gray8  # noqa: E402
from angvel.instrument.validate.grid import ValidationGrid  # noqa: E402
from angvel.instrument.validate.rig import RigConfig, rig_from_dict  # noqa: E402
from angvel.instrument.validate.run import run_validation  # noqa: E402

from angvel.gui.wizard import ValidationWizard, save_wizard_screenshots  # noqa: E402
from angvel.gui.wizard.screenshots import PAGE_FILES  # noqa: E402
from angvel.gui.wizard.grid_fields import GridFields, RangeSpec, validation_settings  # noqa: E402

STEP_MS = 30_000
#: 2 D × 2 Ω over the paper's ranges: enough runs to stop in the middle, a couple of seconds.
FOUR = GridFields(1200.0, 0.0, RangeSpec(1150.0, 1305.0, 2), RangeSpec(223.0, 655.0, 2))


@pytest.fixture
def make_wizard(qtbot, tmp_path):
    made = []

    def make(**kwargs):
        w = ValidationWizard(out_dir=tmp_path / "out", **kwargs)
        qtbot.addWidget(w)
        w.show()
        made.append(w)
        return w

    yield make
    for w in made:
        assert w.shutdown(10.0), "the wizard's threads did not end"


def _next_enabled(w) -> bool:
    return w.button(QWizard.WizardButton.NextButton).isEnabled()


def _connect(qtbot, w):
    w.setup_page.connect_devices()
    qtbot.waitUntil(w.setup_page.isComplete, timeout=STEP_MS)
    assert _next_enabled(w)


def _to_grid(qtbot, w, fields: GridFields | None):
    _connect(qtbot, w)
    w.next()
    assert w.currentId() == ValidationWizard.GRID
    page = w.grid_page
    if fields is None:
        page.paper_button.click()
    else:
        page.set_fields(fields)
    qtbot.waitUntil(lambda: not page.checking, timeout=STEP_MS)
    return page


def _run(qtbot, w, fields: GridFields | None, timeout_ms: int = 120_000, watch=None):
    page = _to_grid(qtbot, w, fields)
    assert page.isComplete(), page.message.text()
    w.next()
    qtbot.waitUntil(lambda: w.preview_page.preview is not None, timeout=STEP_MS)
    w.next()
    run = w.run_page
    if watch is not None:
        watch.start(10)
    with qtbot.waitSignal(run.run_finished, timeout=timeout_ms):
        run.start()
    if watch is not None:
        watch.stop()
    assert _next_enabled(w)
    w.next()
    assert w.currentId() == ValidationWizard.RESULTS
    return w.state.outcome


@pytest.mark.slow
def test_the_paper_grid_end_to_end_gives_the_numbers_of_instrument_validate(qtbot, make_wizard, paper_scene, tmp_path):
    w = make_wizard()
    # the GUI thread must stay free while the runs go on: a 10 ms timer measures its gaps
    gaps, last = [], [0.0]

    def tick():
        now = time.perf_counter()
        if last[0]:
            gaps.append(now - last[0])
        last[0] = now

    timer = QTimer()
    timer.timeout.connect(tick)
    outcome = _run(qtbot, w, None, watch=timer)
    assert outcome.complete and not outcome.cancelled
    result = outcome.result
    assert result.grid.name == "paper" and len(result.runs) == 70
    shown = w.results_page.mean
    assert w.results_page.table.rowCount() == 70
    assert "PASS" in w.results_page.verdict.text() and f"{result.mean:.4f}" in w.results_page.verdict.text()

    # the same grid through angvel.instrument.validate directly, on a fresh bench with the same seed
    from angvel.drivers.compose import build_rig

    with build_rig(RigConfig.virtual(seed=0)) as rig:
        direct = run_validation(rig.open_validation(), ValidationGrid.paper(), paper_scene,
                                validation_settings(60.0, 100_000.0))
    assert np.array_equal(outcome.correlations, direct.correlations)
    assert shown == direct.mean and result.std == direct.std
    assert direct.mean >= 0.90 and result.passed
    gaps = np.array(gaps)
    print(f"\nwizard mean R_xy = {shown:.6f} ± {result.std:.6f} (direct {direct.mean:.6f}); GUI-thread gaps "
          f"over {gaps.size} ticks: 99th percentile {np.percentile(gaps, 99) * 1e3:.0f} ms, max {gaps.max() * 1e3:.0f} ms")
    # a plot repaint (Python, on the GUI thread, sharing the GIL with the run) takes ~50 ms
    # here; single longer gaps come from the OS when other jobs load the 2 cores
    assert np.percentile(gaps, 99) < 0.15 and gaps.max() < 2.0

    # the report, next to the raw data
    out = tmp_path / "raw" / "campaign-1"
    w.results_page.out_dir.setText(str(out))
    with qtbot.waitSignal(w.results_page.save_finished, timeout=STEP_MS):
        w.results_page.save_button.click()
    assert not w.results_page.message.is_error, w.results_page.message.text()
    report = json.loads((out / "report.json").read_text())
    assert report["n_runs"] == 70 and report["mean"] == direct.mean and report["passed"]
    image, _ = decode_png_gray8((out / "figure.png").read_bytes())
    assert image.ndim == 2 and image.max() == 255
    bursts = np.load(out / "bursts.npz")
    assert np.array_equal(bursts["correlation"], direct.correlations)
    assert np.array_equal(bursts["measured_069"], direct.runs[69].measured)


@pytest.mark.slow
def test_cancel_mid_run_stops_after_the_current_run(qtbot, make_wizard):
    w = make_wizard()
    page = _to_grid(qtbot, w, FOUR)
    assert page.isComplete()
    w.next()
    w.next()
    run = w.run_page
    run.start()
    assert run.running and not _next_enabled(w)
    assert not w.button(QWizard.WizardButton.BackButton).isEnabled()
    qtbot.waitUntil(lambda: run.progress.value() >= 1, timeout=STEP_MS)
    with qtbot.waitSignal(run.run_finished, timeout=STEP_MS):
        run.stop_button.click()
    outcome = w.state.outcome
    assert outcome.cancelled and not outcome.complete
    assert 1 <= len(outcome.runs) < 4 and outcome.n_planned == 4
    assert not w.state.device.busy
    rig = w.state.rig
    assert rig.dmd.state is not DmdState.FAILED
    assert _next_enabled(w)
    w.next()
    assert "INCOMPLETE" in w.results_page.verdict.text()
    assert w.results_page.table.rowCount() == len(outcome.runs)
    assert not w.results_page.save_button.isEnabled()

    # the rig is fine afterwards: back to the run page and a full run of one point
    w.back()
    w.back()
    w.back()
    one = GridFields(1200.0, 0.0, RangeSpec(1250.0, 1250.0, 1), RangeSpec(654.0, 654.0, 1))
    w.grid_page.set_fields(one)
    qtbot.waitUntil(lambda: not w.grid_page.checking, timeout=STEP_MS)
    w.next()
    w.next()
    with qtbot.waitSignal(run.run_finished, timeout=STEP_MS):
        run.start()
    assert w.state.outcome.complete and w.state.outcome.result.mean > 0.99


def test_closing_the_wizard_mid_run_waits_for_the_current_run(qtbot, tmp_path):
    # as the main window opens it: deleted on close
    w = ValidationWizard(out_dir=tmp_path)
    w.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
    w.show()
    _to_grid(qtbot, w, FOUR)
    w.next()
    w.next()
    run, threads, ended = w.run_page, (w.state.device, w.state.compute), []
    run.run_finished.connect(lambda: ended.append(w.state.outcome))
    run.start()
    qtbot.waitUntil(lambda: run.progress.value() >= 1, timeout=STEP_MS)
    with qtbot.waitSignal(w.destroyed, timeout=STEP_MS):
        w.close()  # the window stays until the run in progress ends, then closes the rig
        assert w.isVisible()
    assert ended and ended[0].cancelled and 1 <= len(ended[0].runs) < 4
    assert not any(t.alive for t in threads)  # the wizard outlived its threads


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(omega=RangeSpec(223.0, 50_000.0, 3)), "too fast to sample"),
        (dict(D=RangeSpec(1150.0, 1305.0, 0)), "empty"),
        (dict(omega=RangeSpec(655.0, 223.0, 3)), "empty"),
        (dict(frame_rate_hz=5000.0), "too fast for a DAQ"),
        (dict(D=RangeSpec(2500.0, 2600.0, 2)), "never crosses"),
    ],
)
def test_a_bad_grid_shows_a_message_and_blocks_next(qtbot, make_wizard, change, words):
    w = make_wizard()
    page = _to_grid(qtbot, w, replace(GridFields.paper(), **change))
    assert not page.isComplete() and not _next_enabled(w)
    assert page.message.is_error and words in page.message.text(), page.message.text()
    # fixing it (the preset) enables Next again
    page.paper_button.click()
    qtbot.waitUntil(lambda: not page.checking, timeout=STEP_MS)
    assert page.isComplete() and _next_enabled(w) and not page.message.is_error


def test_an_absent_device_is_named_on_the_setup_page(qtbot, make_wizard):
    config = rig_from_dict({
        "rig": {"name": "lab"},
        "slm": {"kind": "external"},
        "dmd": {"kind": "lightcrafter"},
        "display": {"kind": "qt", "screen": "HDMI-2"},
        "daq": {"kind": "serial", "options": {"url": "/dev/nonexistent-angvel-daq"}},
    })
    w = make_wizard(rig=config)
    page = w.setup_page
    page.connect_devices()
    qtbot.waitUntil(lambda: w.state.connection is not None, timeout=STEP_MS)
    assert not page.isComplete() and not _next_enabled(w)
    rows = {page.devices.item(r, 0).text(): page.devices.item(r, 1).text() for r in range(3)}
    assert "LightCrafter" in rows["DMD"] or "USB" in rows["DMD"]
    assert rows["DMD"].startswith("✗") and rows["DAQ"].startswith("✗")
    assert "/dev/nonexistent-angvel-daq" in rows["DAQ"]
    assert page.message.is_error and "not found" in page.message.text()


def test_an_unknown_scene_is_a_message(qtbot, make_wizard):
    w = make_wizard()
    page = w.setup_page
    qtbot.waitUntil(lambda: w.state.scene is not None, timeout=STEP_MS)
    page.scene_edit.setText("no-such-scene")
    page.load_scene()
    qtbot.waitUntil(lambda: page.message.is_error, timeout=STEP_MS)
    assert "no-such-scene" in page.message.text() and not page.isComplete()


@pytest.mark.slow
def test_the_screenshots_of_every_page(qapp, tmp_path):
    paths = save_wizard_screenshots(tmp_path / "shots", seed=0, fields=FOUR)
    assert [p.name for p in paths] == list(PAGE_FILES)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
