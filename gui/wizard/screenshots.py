"""``angvel gui --wizard-screenshots DIR``: walk the wizard on the virtual bench and save one
PNG per page.

The walk waits on the wizard's own signals in a nested event loop (no polling of
processEvents): connect, check the grid, preview, run, save into a temporary directory.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

from PySide6.QtCore import QEvent, QEventLoop, QTimer
from PySide6.QtWidgets import QApplication

from angvel.instrument.errors import AngvelError
from angvel.instrument.validate.grid import ValidationGrid

from angvel.gui.wizard.grid_fields import GridFields, RangeSpec

#: The pages' file names, in order.
PAGE_FILES = ("wizard-1-setup.png", "wizard-2-grid.png", "wizard-3-preview.png", "wizard-4-run.png",
              "wizard-5-results.png")
#: Longest wait for one step, s.
STEP_TIMEOUT_S = 120.0


class WizardWalkError(AngvelError):
    """A step of the screenshot walk did not finish (the message says which)."""


def small_paper_grid() -> GridFields:
    """3 D × 3 Ω over the paper's ranges (9 runs, a few seconds on the bench)."""
    g = ValidationGrid.paper()
    return GridFields(g.R, g.phi, RangeSpec(g.D[0], g.D[-1], 3), RangeSpec(g.omega[0], g.omega[-1], 3))


def wait_for(condition: Callable[[], bool], signals: list, what: str, timeout_s: float = STEP_TIMEOUT_S) -> None:
    """Run the event loop until ``condition()`` holds, re-testing it when one of ``signals``
    fires. Raises WizardWalkError after ``timeout_s`` (s)."""
    if condition():
        return
    loop = QEventLoop()

    def test(*_: object) -> None:
        if condition():
            loop.quit()

    for s in signals:
        s.connect(test)
    timer = QTimer()
    timer.setSingleShot(True)
    timer.timeout.connect(loop.quit)
    timer.start(int(timeout_s * 1000))
    try:
        loop.exec()
    finally:
        timer.stop()
        for s in signals:
            s.disconnect(test)
    if not condition():
        raise WizardWalkError(f"the wizard did not {what} within {timeout_s:g} s")


def settle(ms: int) -> None:
    """Run the event loop for ``ms`` milliseconds (queued layout and paint events)."""
    loop = QEventLoop()
    QTimer.singleShot(ms, loop.quit)
    loop.exec()


def save_wizard_screenshots(directory: Path, *, seed: int = 0, fields: GridFields | None = None) -> list[Path]:
    """Walk the wizard on the virtual bench (noise ``seed``) over ``fields`` (default
    :func:`small_paper_grid`) and save one PNG per page into ``directory`` (created);
    returns the paths in page order. Creates a QApplication if there is none (offscreen
    when there is no display). Raises
    WizardWalkError if a step does not finish, or the page's error if one shows."""
    from angvel.gui.wizard.wizard import ValidationWizard

    app = QApplication.instance()
    if app is None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # no screen to open: render offscreen (a headless lab PC, CI) instead of aborting
            os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        app = QApplication([])
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    # the report of the walk is written and then thrown away: only the pictures are wanted
    scratch = tempfile.TemporaryDirectory(prefix="angvel-wizard-")
    wizard = ValidationWizard(out_dir=Path(scratch.name) / "validation")
    wizard.resize(wizard.sizeHint())
    paths: list[Path] = []

    def shot(k: int) -> None:
        settle(100)  # let the page lay itself out and paint before it is grabbed
        path = out / PAGE_FILES[k]
        if not wizard.grab().save(str(path), "PNG"):
            raise WizardWalkError(f"could not write {path}")
        paths.append(path)

    try:
        wizard.show()
        setup, grid, preview, run, results = (wizard.setup_page, wizard.grid_page, wizard.preview_page,
                                              wizard.run_page, wizard.results_page)
        setup.seed.setValue(seed)
        setup.connect_devices()
        wait_for(lambda: setup.isComplete() or setup.message.is_error, [setup.completeChanged],
                 "load the scene and connect the bench")
        if not setup.isComplete():
            raise WizardWalkError(f"the setup page refused: {setup.message.text()}")
        shot(0)
        wizard.next()
        grid.set_fields(fields or small_paper_grid())
        wait_for(lambda: not grid.checking, [grid.completeChanged], "check the grid")
        if not grid.isComplete():
            raise WizardWalkError(f"the grid was refused: {grid.message.text()}")
        shot(1)
        wizard.next()
        wait_for(lambda: preview.preview is not None or preview.message.is_error,
                 [preview.preview_ready, preview.preview_failed], "render the preview")
        if preview.preview is None:
            raise WizardWalkError(f"the preview failed: {preview.message.text()}")
        shot(2)
        wizard.next()
        run.start()
        wait_for(lambda: not run.running, [run.run_finished], "finish the runs")
        if not wizard.state.outcome.complete:
            raise WizardWalkError(f"the run did not complete: {run.message.text()}")
        shot(3)
        wizard.next()
        results.save()
        wait_for(lambda: bool(wizard.state.saved) or results.message.is_error, [results.save_finished],
                 "save the report", 30.0)
        if not wizard.state.saved:
            raise WizardWalkError(f"the report was not saved: {results.message.text()}")
        shot(4)
    finally:
        wizard.shutdown(5.0)
        wizard.hide()
        wizard.deleteLater()
        app.sendPostedEvents(None, QEvent.Type.DeferredDelete)  # delete it now, not at the caller's next loop
        scratch.cleanup()
    return paths
