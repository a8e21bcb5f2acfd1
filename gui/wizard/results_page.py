"""Page 5: results — each run's normalised maximum cross-correlation (Eq. 2), mean ± std,
pass/fail of the mean against the threshold (paper: 0.90), and saving the report.

The numbers are those of :class:`angvel.instrument.validate.run.ValidationResult`; the report is
:func:`angvel.instrument.validate.report.write_report` (``report.json`` and ``figure.png``) plus the
per-run bursts (``bursts.npz``), written on the compute thread into the chosen directory.

A grid that was stopped (or failed) part-way has no verdict, but its runs can be saved with
"Save partial report": ``report.json`` of the runs made (:func:`partial_report_dict`: it says
``"partial": true`` and how many of how many points were run, lists the points not run, and has
no pass/fail) and their ``bursts.npz``; no ``figure.png``, whose map needs every point.
"""

from __future__ import annotations

import json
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

from angvel.instrument.validate.report import report_dict, write_report
from angvel.instrument.validate.run import RunResult, ValidationResult

from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.runner import RunOutcome
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel

_COLUMNS = ("run", "D (px)", "Ω (rad/s)", "frames", "R_xy (Eq. 2)", "≥ threshold", "lost samples")


def save_results(result: ValidationResult, out_dir: Path) -> tuple[Path, ...]:
    """Write report.json and figure.png (angvel.instrument.validate.report) and bursts.npz (every
    run's D px, Ω rad/s, correlation and measured / simulated bursts) into ``out_dir``."""
    report, figure = write_report(result, out_dir)
    return (report, figure, write_bursts(result.runs, Path(out_dir) / "bursts.npz"))


def write_bursts(runs: tuple[RunResult, ...], path: Path) -> Path:
    """Write every run's D px, Ω rad/s, correlation and measured / simulated bursts to the
    ``.npz`` file ``path``; returns it."""
    arrays: dict[str, np.ndarray] = {
        "D_px": np.array([r.point.D for r in runs]),
        "omega_rad_s": np.array([r.point.omega for r in runs]),
        "correlation": np.array([r.correlation for r in runs]),
    }
    for k, r in enumerate(runs):
        arrays[f"measured_{k:03d}"] = r.measured
        arrays[f"simulated_{k:03d}"] = r.simulated
    np.savez_compressed(path, **arrays)
    return path


def partial_report_dict(outcome: RunOutcome) -> dict:
    """report.json of a grid stopped or failed part-way: :func:`~angvel.instrument.validate.report.report_dict`
    of the runs made, marked ``partial`` with ``n_runs_done`` of ``n_runs_planned``, why it
    stopped, the points not run, no verdict (``passed`` null) and no figure. Raises
    ValueError for an outcome without runs or a complete one."""
    result = outcome.partial
    if result is None or outcome.complete:
        raise ValueError("a partial report needs a grid stopped part-way with at least one run made")
    done, planned = len(result.runs), outcome.n_planned
    why = "stopped by the user" if outcome.cancelled else f"failed: {outcome.error}"
    full = report_dict(result)
    full.update(
        passed=None,
        verdict=f"INCOMPLETE: {done} of {planned} points run ({why}); mean of the runs made "
        f"{result.mean:.4f} ± {result.std:.4f}; no verdict",
        figure={"file": None, "note": "figure.png maps every point of the grid: not written for a partial grid"},
    )
    return {
        "partial": True,
        "n_runs_done": done,
        "n_runs_planned": planned,
        "stopped": why,
        "points_not_run": [p.describe() for p in result.grid.points[done:]],
        **full,
    }


def save_partial_results(outcome: RunOutcome, out_dir: Path) -> tuple[Path, ...]:
    """Write :func:`partial_report_dict` as report.json and the runs made as bursts.npz into
    ``out_dir`` (created); returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.json"
    report.write_text(json.dumps(partial_report_dict(outcome), indent=2) + "\n")
    assert outcome.partial is not None  # checked by partial_report_dict
    return (report, write_bursts(outcome.partial.runs, out / "bursts.npz"))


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
        self.save_partial_button = QPushButton("Save partial report")
        self.save_partial_button.setToolTip("report.json (marked partial) and bursts.npz of the runs made")
        self.save_partial_button.setEnabled(False)
        self.message = MessageLabel()
        row = QHBoxLayout()
        row.addWidget(QLabel("Save into"))
        row.addWidget(self.out_dir, 1)
        row.addWidget(self.browse)
        row.addWidget(self.save_button)
        row.addWidget(self.save_partial_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.verdict)
        layout.addWidget(self.table, 1)
        layout.addLayout(row)
        layout.addWidget(self.message)

        self.browse.clicked.connect(self._browse)
        self.save_button.clicked.connect(self.save)
        self.save_partial_button.clicked.connect(self.save_partial)
        state.compute.signals.done.connect(self._job_done)
        state.outcome_changed.connect(self.initializePage)

    def initializePage(self) -> None:  # noqa: N802 (Qt's name)
        """Fill the table and the verdict from the run's outcome."""
        outcome = self.state.outcome
        self.table.setRowCount(0)
        self.message.clear()
        self.save_partial_button.setEnabled(False)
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
            self.save_partial_button.setEnabled(outcome.partial is not None)
            self.message.info("the full report needs every point of the grid (its figure maps the whole grid); "
                              "Save partial report writes report.json, marked partial, and bursts.npz of the runs made")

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

    def save_partial(self) -> None:
        """Write the report of the runs made of a stopped or failed grid (compute thread)."""
        outcome = self.state.outcome
        if outcome is None or outcome.complete or outcome.partial is None:
            return
        text = self.out_dir.text().strip()
        if not text:
            self.message.error("choose a directory to save into")
            return
        out = Path(text).expanduser()
        self.save_partial_button.setEnabled(False)
        self.message.info(f"writing the partial report into {out}…")
        self.state.compute.submit("save", lambda report: save_partial_results(outcome, out))

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Directory of the raw data", self.out_dir.text())
        if d:
            self.out_dir.setText(d)

    def _job_done(self, result: JobResult) -> None:
        if result.tag != "save":
            return
        outcome = self.state.outcome
        self.save_button.setEnabled(outcome is not None and outcome.complete)
        self.save_partial_button.setEnabled(outcome is not None and not outcome.complete and outcome.partial is not None)
        if result.ok:
            self.state.saved = tuple(result.value)
            paths = result.value
            self.message.ok(f"wrote {', '.join(p.name for p in paths)} into {paths[0].parent}")
        else:
            self.message.error(f"could not save: {result.error}")
        self.save_finished.emit()
