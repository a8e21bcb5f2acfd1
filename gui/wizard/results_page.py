"""Page 5: results — each run's normalised maximum cross-correlation (Eq. 2), mean ± std,
pass/fail of the mean against the threshold (paper: 0.90), and saving the report.

The numbers are those of :class:`angvel.instrument.validate.run.ValidationResult`; the report is
:func:`angvel.instrument.validate.report.write_report` (``report.json`` and ``figure.png``) plus the
per-run bursts (``bursts.npz``), written on the compute thread into the chosen directory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWizardPage,
)

from angvel.instrument.validate.report import write_report
from angvel.instrument.validate.run import ValidationResult

from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel

_COLUMNS = ("run", "D (px)", "Ω (rad/s)", "frames", "R_xy (Eq. 2)", "≥ threshold", "lost samples")


def save_results(result: ValidationResult, out_dir: Path) -> tuple[Path, ...]:
    """Write report.json and figure.png (angvel.instrument.validate.report) and bursts.npz (every
    run's D px, Ω rad/s, correlation and measured / simulated bursts) into ``out_dir``."""
    report, figure = write_report(result, out_dir)
    bursts = Path(out_dir) / "bursts.npz"
    arrays: dict[str, np.ndarray] = {
        "D_px": np.array([r.point.D for r in result.runs]),
        "omega_rad_s": np.array([r.point.omega for r in result.runs]),
        "correlation": result.correlations,
    }
    for k, r in enumerate(result.runs):
        arrays[f"measured_{k:03d}"] = r.measured
        arrays[f"simulated_{k:03d}"] = r.simulated
    np.savez_compressed(bursts, **arrays)
    return (report, figure, bursts)


class ResultsPage(QWizardPage):
    """The per-run table, the summary and the report (module docstring)."""

    #: Emitted when a save ends, written or not.
    save_finished = Signal()

    def __init__(self, state: WizardState, default_dir: Path | None = None) -> None:
        super().__init__()
        self.state = state
        self.setTitle("5 · Results")
        self.setSubTitle("Normalised maximum cross-correlation of each measured burst with its simulation (Eq. 2).")
        self.verdict = QLabel()
        self.verdict.setTextFormat(Qt.TextFormat.RichText)
        self.verdict.setWordWrap(True)
        self.table = QTableWidget(0, len(_COLUMNS))
        self.table.setHorizontalHeaderLabels(list(_COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.out_dir = QLineEdit(str(default_dir) if default_dir is not None else str(Path.cwd() / "validation"))
        self.out_dir.setToolTip("the directory of the raw data; report.json, figure.png and bursts.npz go there")
        self.browse = QPushButton("Browse…")
        self.save_button = QPushButton("Save report")
        self.message = MessageLabel()
        row = QHBoxLayout()
        row.addWidget(QLabel("Save into"))
        row.addWidget(self.out_dir, 1)
        row.addWidget(self.browse)
        row.addWidget(self.save_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.verdict)
        layout.addWidget(self.table, 1)
        layout.addLayout(row)
        layout.addWidget(self.message)

        self.browse.clicked.connect(self._browse)
        self.save_button.clicked.connect(self.save)
        state.compute.signals.done.connect(self._job_done)
        state.outcome_changed.connect(self.initializePage)

    def initializePage(self) -> None:  # noqa: N802 (Qt's name)
        """Fill the table and the verdict from the run's outcome."""
        outcome = self.state.outcome
        self.table.setRowCount(0)
        self.message.clear()
        if outcome is None or not outcome.runs:
            self.verdict.setText("No runs were made." if outcome is not None else "")
            self.save_button.setEnabled(False)
            return
        t = outcome.threshold
        self.table.setRowCount(len(outcome.runs))
        for k, r in enumerate(outcome.runs):
            ok = r.correlation >= t
            cells = (str(k + 1), f"{r.point.D:.2f}", f"{r.point.omega:.2f}", str(r.n_frames),
                     f"{r.correlation:.4f}", "yes" if ok else "NO", str(r.lost_samples))
            for c, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setTextAlignment(Qt.AlignmentFlag.AlignCenter)
                if not ok:
                    item.setForeground(QColor(176, 0, 32))
                self.table.setItem(k, c, item)
        corr = outcome.correlations
        stats = (f"mean R_xy = <b>{corr.mean():.4f} ± {corr.std():.4f}</b> (std over runs), "
                 f"min {corr.min():.4f}, max {corr.max():.4f}; {int(np.count_nonzero(corr < t))} runs below {t:g}")
        if outcome.complete:
            passed = outcome.result.passed
            colour = "#176b1d" if passed else "#b00020"
            self.verdict.setText(
                f"<span style='font-size:16pt; color:{colour}'><b>{'PASS' if passed else 'FAIL'}</b></span> "
                f"&nbsp; {len(corr)} runs: {stats}; pass if the mean ≥ {t:g} (paper Sec. 3.2)."
            )
            self.save_button.setEnabled(True)
        else:
            why = "cancelled" if outcome.cancelled else f"failed ({outcome.error})"
            self.verdict.setText(
                f"<span style='font-size:14pt; color:#8a5a00'><b>INCOMPLETE</b></span> &nbsp; {why} after "
                f"{len(corr)} of {outcome.n_planned} runs — no verdict. Runs made: {stats}."
            )
            self.save_button.setEnabled(False)
            self.message.info("the report needs every run of the grid (its figure maps the whole grid): run it again to save one")

    @property
    def mean(self) -> float | None:
        """The mean correlation shown, or None."""
        o = self.state.outcome
        return float(o.correlations.mean()) if o is not None and o.runs else None

    def save(self) -> None:
        """Write the report into the chosen directory (compute thread)."""
        outcome = self.state.outcome
        if outcome is None or outcome.result is None:
            return
        text = self.out_dir.text().strip()
        if not text:
            self.message.error("choose a directory to save into")
            return
        out, result = Path(text).expanduser(), outcome.result
        self.save_button.setEnabled(False)
        self.message.info(f"writing into {out}…")
        self.state.compute.submit("save", lambda report: save_results(result, out))

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Directory of the raw data", self.out_dir.text())
        if d:
            self.out_dir.setText(d)

    def _job_done(self, result: JobResult) -> None:
        if result.tag != "save":
            return
        self.save_button.setEnabled(self.state.outcome is not None and self.state.outcome.complete)
        if result.ok:
            self.state.saved = tuple(result.value)
            paths = result.value
            self.message.ok(f"wrote {', '.join(p.name for p in paths)} into {paths[0].parent}")
        else:
            self.message.error(f"could not save: {result.error}")
        self.save_finished.emit()
