"""Page 4: the run — progress, each run's measured burst over its simulation as it completes,
and the correlations so far; cancellable.

The runs are :func:`angvel.instrument.validate.run.run_validation` itself, on the device thread
(:func:`angvel.gui.wizard.runner.run_cancellable`). Each finished run comes back as a queued
signal; "Stop after this run" sets a token the run reads between runs, so a cancel never
interrupts a recording and the rig is left as after a normal run.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QHBoxLayout, QProgressBar, QPushButton, QVBoxLayout, QWizard, QWizardPage

from angvel.instrument.validate.run import RunResult

from angvel.gui.panels.elided import ElidedLabel
from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.plots import BurstPlot
from angvel.gui.wizard.runner import CancelToken, RunOutcome, run_cancellable
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel


class RunPage(QWizardPage):
    """Start, follow and stop the validation runs (module docstring)."""

    #: Emitted on the GUI thread when a run ends (complete, cancelled or failed).
    run_finished = Signal()

    def __init__(self, state: WizardState) -> None:
        super().__init__()
        self.state = state
        self.setTitle("4 · The run")
        self.setSubTitle("Each video is uploaded, played and recorded; its measured burst is drawn over the simulation.")
        self._token: CancelToken | None = None
        self._runs: list[RunResult] = []

        self.start_button = QPushButton("Start")
        self.stop_button = QPushButton("Stop")
        self.stop_button.setToolTip("end the grid after the point being recorded; the points made can be saved")
        self.stop_button.setEnabled(False)
        self.progress = QProgressBar()
        self.progress.setFormat("%v / %m runs")
        # two lines of fixed height: a new status never re-lays out the page (a repaint of the
        # plots is most of what the GUI thread does during a run)
        self.status = ElidedLabel("not started", lines=2, wrap=True)
        self.plot = BurstPlot("latest run")
        self.corr_plot = pg.PlotWidget(background="w")
        self.corr_plot.setTitle("normalised max cross-correlation (Eq. 2) per run", color="k")
        self.corr_plot.setLabel("bottom", "run")
        self.corr_plot.setLabel("left", "R_xy")
        self.corr_plot.setYRange(0.8, 1.0)
        self.corr_plot.disableAutoRange()
        self._corr_low = 0.8
        self._corr_x: tuple[float, float] | None = None
        self.corr_plot.setMinimumHeight(140)
        self.corr_points = self.corr_plot.plot([], [], pen=None, symbol="o", symbolSize=6,
                                               symbolBrush=(20, 90, 200), symbolPen=None)
        self.threshold_line = pg.InfiniteLine(angle=0, movable=False, pen=pg.mkPen((200, 60, 40), style=pg.QtCore.Qt.PenStyle.DotLine))
        self.corr_plot.addItem(self.threshold_line)
        self.message = MessageLabel()

        buttons = QHBoxLayout()
        buttons.addWidget(self.start_button)
        buttons.addWidget(self.stop_button)
        buttons.addStretch(1)
        layout = QVBoxLayout(self)
        layout.addLayout(buttons)
        layout.addWidget(self.progress)
        layout.addWidget(self.status)
        layout.addWidget(self.plot, 2)
        layout.addWidget(self.corr_plot, 1)
        layout.addWidget(self.message)

        self.start_button.clicked.connect(self.start)
        self.stop_button.clicked.connect(self.cancel)
        state.device.signals.progress.connect(self._progress)
        state.device.signals.done.connect(self._job_done)

    # -- Qt ---------------------------------------------------------------------------------------

    def initializePage(self) -> None:  # noqa: N802 (Qt's name)
        """Show the planned number of runs; a previous outcome is kept until Start."""
        check = self.state.check
        n = len(check.frames) if check is not None and check.ok else 0
        if not self.running and self.state.outcome is None:
            self.progress.setRange(0, max(n, 1))
            self.progress.setValue(0)
            self.status.setText(f"{n} runs planned on the {self.state.config.name} rig; press Start.")
            if n:
                self._fix_axes(n, max(check.frames))
        self.threshold_line.setValue(self.state.settings().threshold)

    def _fix_axes(self, n_runs: int, n_frames: int) -> None:
        """Fix both plots' axes for a grid of ``n_runs`` points of at most ``n_frames`` frames.
        Called when the page opens, so the axes are laid out and painted before Start: a range
        change makes pyqtgraph regenerate an axis (tens of ms of Python on the GUI thread, while
        the run's threads compete for the GIL); a range left as it is costs nothing."""
        self.plot.set_frames(n_frames)  # one frame axis for the whole grid
        x_range = (0.5, n_runs + 0.5)
        if self._corr_x != x_range:
            self._corr_x = x_range
            self.corr_plot.setXRange(*x_range, padding=0)
        if self._corr_low != 0.8:
            self._corr_low = 0.8
            self.corr_plot.setYRange(0.8, 1.0)

    def isComplete(self) -> bool:  # noqa: N802
        """Next once a run has ended."""
        return not self.running and self.state.outcome is not None

    @property
    def running(self) -> bool:
        """True from Start until the run's end arrives."""
        return self._token is not None

    # -- actions ----------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the runs of the checked grid on the device thread."""
        check, scene, rig = self.state.check, self.state.scene, self.state.rig
        if self.running:
            return
        if check is None or not check.ok or scene is None or rig is None:
            self.message.error("nothing to run: connect the rig (page 1) and check the grid (page 2)")
            return
        token = CancelToken()
        self._token = token
        self._runs = []
        self.state.set_outcome(None)
        grid, settings = check.grid, self.state.settings()
        self.progress.setRange(0, len(grid))
        self.progress.setValue(0)
        self.corr_points.setData([], [])
        self.plot.show_bursts(None, None, keep_range=True)
        self._fix_axes(len(grid), max(check.frames))  # unchanged since the page opened: no repaint of the axes
        self.status.setText("showing the hologram and uploading the first video…")
        self.message.clear()
        self._set_running(True)
        self.state.device.submit(
            "run", lambda report: run_cancellable(rig, grid, scene, settings, token, lambda i, n, r: report((i, n, r)))
        )

    def cancel(self) -> None:
        """Stop after the run in progress (the GUI thread does not wait for it)."""
        if self._token is not None and not self._token.cancelled:
            self._token.cancel()
            self.stop_button.setEnabled(False)
            self.status.setText(self.status.text() + " — stopping after this point…")

    # -- results ----------------------------------------------------------------------------------

    def _set_running(self, on: bool) -> None:
        self.start_button.setEnabled(not on)
        self.stop_button.setEnabled(on)
        self.completeChanged.emit()
        wizard = self.wizard()
        if wizard is not None:  # after completeChanged: QWizard has just updated its buttons
            wizard.button(QWizard.WizardButton.BackButton).setEnabled(not on)

    def _progress(self, tag: str, payload: object) -> None:
        if tag != "run":
            return
        i, n, run = payload  # type: ignore[misc]
        self._runs.append(run)
        self.progress.setValue(i + 1)
        p = run.point
        self.status.setText(f"run {i + 1} of {n}: D = {p.D:g} px, Ω = {p.omega:g} rad/s, {run.n_frames} frames, "
                            f"R_xy = {run.correlation:.4f}"
                            + (" — stopping after this point…" if self._token is not None and self._token.cancelled else ""))
        # the title stays (the status line above says which run): a new title re-lays out the
        # plot's axes, which doubles the cost of its repaint
        self.plot.show_bursts(run.measured, run.simulated, keep_range=True)
        corr = np.array([r.correlation for r in self._runs])
        self.corr_points.setData(np.arange(1, corr.size + 1), corr)
        low = min(0.8, float(corr.min()) - 0.01)
        if low < self._corr_low:  # change the range only when a point falls below it
            self._corr_low = low
            self.corr_plot.setYRange(low, 1.0)

    def _job_done(self, result: JobResult) -> None:
        if result.tag != "run":
            return
        self._token = None
        if result.ok:
            outcome: RunOutcome = result.value
        else:  # bad input caught by plan_runs, or an unexpected failure: keep what was made
            outcome = RunOutcome(None, tuple(self._runs), self.progress.maximum(), error=result.error,
                                 threshold=self.state.settings().threshold)
        self._set_running(False)
        if outcome.complete:
            self.message.ok(f"{len(outcome.runs)} runs done in {outcome.result.elapsed_s:.1f} s")
        elif outcome.cancelled:
            self.message.info(f"stopped after {len(outcome.runs)} of {outcome.n_planned} runs; "
                              "Next: save a partial report of them")
        else:
            self.message.error(f"the run failed after {len(outcome.runs)} of {outcome.n_planned} runs: {outcome.error}")
        self.state.set_outcome(outcome)
        self.completeChanged.emit()
        self.run_finished.emit()
