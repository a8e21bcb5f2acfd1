"""The DMD validation-run wizard (paper Sec. 3): setup → grid → preview → run → results.

Work that touches a device runs on the wizard's device thread, anything else slow on its
compute thread (:mod:`angvel.gui.wizard.jobs`); the GUI thread only submits and receives queued
signals. Closing the wizard during a run stops after the current run, then closes.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QCloseEvent
from PySide6.QtWidgets import QWidget, QWizard

from angvel.instrument.validate.rig import RigConfig, load_rig

from angvel.gui.wizard.grid_page import GridPage
from angvel.gui.wizard.preview_page import PreviewPage
from angvel.gui.wizard.results_page import ResultsPage
from angvel.gui.wizard.run_page import RunPage
from angvel.gui.wizard.setup_page import SetupPage
from angvel.gui.wizard.state import WizardState


class ValidationWizard(QWizard):
    """The validation wizard.

    parent: the owning window; rig: a :class:`~angvel.instrument.validate.rig.RigConfig` (or the
    path of a rig TOML file), None for the virtual bench; out_dir: the default directory of
    the report. Rigs whose SLM or video port is a Qt window (a rig of simulated devices behind
    their real transports too) run with those windows on the GUI thread
    (:mod:`angvel.gui.wizard.qt_rig`).
    Raises RigConfigError for a bad rig file (the main window shows it). One wizard per
    validation: once it is closed its worker threads have ended.
    """

    SETUP, GRID, PREVIEW, RUN, RESULTS = range(5)

    def __init__(self, parent: QWidget | None = None, *, rig: RigConfig | str | Path | None = None,
                 out_dir: Path | None = None) -> None:
        super().__init__(parent)
        config = load_rig(rig) if isinstance(rig, (str, Path)) else rig
        self.setWindowTitle("angvel — DMD validation run")
        self.setWizardStyle(QWizard.WizardStyle.ClassicStyle)
        self.setOption(QWizard.WizardOption.NoBackButtonOnStartPage, True)
        self.state = WizardState(config, self)
        self.setup_page = SetupPage(self.state)
        self.grid_page = GridPage(self.state)
        self.preview_page = PreviewPage(self.state)
        self.run_page = RunPage(self.state)
        self.results_page = ResultsPage(self.state, out_dir)
        for pid, page in enumerate((self.setup_page, self.grid_page, self.preview_page, self.run_page, self.results_page)):
            self.setPage(pid, page)
        self.setStartId(self.SETUP)
        self._close_pending: int | None = None
        self._shut = False
        self._delete_when_stopped = False
        self._threads_stopped = 0
        self.run_page.run_finished.connect(self._run_finished)
        self.state.device.signals.stopped.connect(self._thread_stopped)
        self.state.compute.signals.stopped.connect(self._thread_stopped)

    def sizeHint(self) -> QSize:  # noqa: N802 (Qt's name)
        """Room for the plots."""
        return QSize(960, 760)

    # -- closing -----------------------------------------------------------------------------------

    def done(self, result: int) -> None:
        """Finish or cancel the wizard; during a run, stop after the current run first (the
        window stays until then, without waiting on the GUI thread)."""
        if self.run_page.running:
            self._close_pending = result
            self.run_page.cancel()
            return
        self._hold_deletion()
        self.shutdown()
        super().done(result)

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        """Closing the window: as Cancel (stop after the current run first)."""
        if self.run_page.running:
            event.ignore()
            self.done(QWizard.DialogCode.Rejected)
            return
        self._hold_deletion()
        self.shutdown()
        super().closeEvent(event)

    def _hold_deletion(self) -> None:
        # With WA_DeleteOnClose the wizard would be deleted while its threads still close
        # the rig and report; it deletes itself once they have ended instead.
        if self.testAttribute(Qt.WidgetAttribute.WA_DeleteOnClose):
            self.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose, False)
            self._delete_when_stopped = True

    def _thread_stopped(self) -> None:
        # each thread says so once, as the last thing it does
        self._threads_stopped += 1
        if self._delete_when_stopped and self._threads_stopped == 2:
            self.deleteLater()

    def _run_finished(self) -> None:
        if self._close_pending is not None:
            result, self._close_pending = self._close_pending, None
            self.done(result)

    def shutdown(self, timeout_s: float = 0.0) -> bool:
        """Close the rig and end the worker threads (idempotent); wait up to ``timeout_s``
        (s) for them — 0 by default: the threads finish on their own (a rig with Qt windows
        needs the GUI thread's event loop to close). Returns True if they have ended."""
        if not self._shut:
            self._shut = True
            return self.state.shutdown(timeout_s)
        return self.state.device.stop(timeout_s) and self.state.compute.stop(timeout_s)
