"""Acquisition controls: start / stop, record to file (a file dialog; a default name in the
data directory), fitter preset, Ω model and DAQ sample rate. Emits requests; the window
turns them into a :class:`~angvel.gui.engine.RunSpec`. Under the model, what the chosen
(preset, model) pair is expected to give — its avg σ/Ω and throughput from a trade-off table
(``angvel tradeoff``; by default the one measured for the bundled models, docs/tradeoff.md).
"""

from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QHBoxLayout,
                               QLabel, QLineEdit, QPushButton, QWidget)

from angvel.instrument.acquire.model import MODEL_NAMES, trained_preset_of
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.tradeoff import live_row, load_tradeoff
from angvel.instrument.signal.presets import PRESETS


def default_record_name(directory: Path) -> Path:
    """A new file name in ``directory``: ``angvel-YYYYmmdd-HHMMSS.h5`` (local time)."""
    return Path(directory) / time.strftime("angvel-%Y%m%d-%H%M%S.h5")


def expected_text(rows: list[dict], preset: str, model: str) -> str:
    """What a trade-off table says a live run of ``model`` with ``preset`` gets, in words:
    ``"±6.3 % σ/Ω, 160 bursts/s/core, 10.6 % flagged"``; or that the table has no such row."""
    row = live_row(rows, preset, model)
    if row is None:
        return f"no measured trade-off for {model or 'no model'} with {preset}"
    sigma = "σ/Ω not determined" if row["avg_rel_sigma"] is None else f"±{100 * row['avg_rel_sigma']:.1f} % σ/Ω"
    return f"{sigma}, {row['fits_per_s_per_core']:.0f} bursts/s/core, {100 * row['flagged']:.1f} % flagged"


class ControlsPanel(QWidget):
    """The controls (see the module docstring). tradeoff_table: the ``tradeoff.json`` the
    expected σ/Ω and throughput are read from (None: the bundled one)."""

    startRequested = Signal()
    stopRequested = Signal()

    def __init__(self, data_dir: Path, parent: QWidget | None = None, tradeoff_table: Path | None = None) -> None:
        super().__init__(parent)
        try:
            self._tradeoff: list[dict] = load_tradeoff(tradeoff_table)
            self._tradeoff_error = ""
        except ParameterError as exc:
            self._tradeoff, self._tradeoff_error = [], str(exc)
        self.expected = QLabel()
        self.expected.setWordWrap(True)
        self.data_dir = Path(data_dir)
        self.start_button = QPushButton("Start (F5)")
        self.stop_button = QPushButton("Stop (Shift+F5)")
        self.stop_button.setEnabled(False)
        self.start_button.clicked.connect(self.startRequested)
        self.stop_button.clicked.connect(self.stopRequested)
        self.record = QCheckBox("record (Ctrl+R)")
        self.path = QLineEdit(str(default_record_name(self.data_dir)))
        self.browse = QPushButton("…")
        self.browse.setToolTip("choose the recording file")
        self.browse.clicked.connect(self.choose_file)
        self.preset = QComboBox()
        self.preset.addItems(list(PRESETS))
        self.model = QComboBox()
        self.model.setEditable(True)  # a path to an .onnx model may be typed in
        self.model.addItems(list(MODEL_NAMES))
        self.model.currentTextChanged.connect(self._match_preset)
        self.model.currentTextChanged.connect(self._show_expected)
        self.preset.currentTextChanged.connect(self._show_expected)
        self.rate = QDoubleSpinBox()
        self.rate.setRange(1.0, 2000.0)
        self.rate.setDecimals(1)
        self.rate.setSuffix(" kS/s")
        self.rate.setValue(100.0)
        buttons = QHBoxLayout()
        buttons.addWidget(self.start_button)
        buttons.addWidget(self.stop_button)
        rec = QHBoxLayout()
        rec.addWidget(self.record)
        rec.addWidget(self.path, 1)
        rec.addWidget(self.browse)
        form = QFormLayout(self)
        form.addRow(buttons)
        form.addRow(rec)
        form.addRow("fitter preset", self.preset)
        form.addRow("Ω model", self.model)
        form.addRow("expected", self.expected)
        form.addRow("sample rate", self.rate)
        self._show_expected()

    def _show_expected(self, *_: object) -> None:
        # the chosen pair's avg σ/Ω and throughput from the trade-off table (docs/tradeoff.md)
        if self._tradeoff_error:
            self.expected.setText("no trade-off table")
            self.expected.setToolTip(self._tradeoff_error)
            return
        self.expected.setText(expected_text(self._tradeoff, self.preset.currentText(), self.model.currentText().strip()))
        self.expected.setToolTip("from the trade-off table (angvel tradeoff, docs/tradeoff.md): avg σ/Ω over "
                                 "50–800 rad/s and bursts fitted and estimated per second on one core")

    def _match_preset(self, model: str) -> None:
        # a model only knows the features of the fitter preset it was trained on: choosing it
        # chooses that preset (its card says which; a typed path without a card changes nothing)
        preset = trained_preset_of(model.strip()) if model.strip() else None
        if preset is not None and preset in PRESETS:
            self.preset.setCurrentText(preset)

    def choose_file(self) -> None:
        """Ask for the recording file (a save dialog starting in the data directory)."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        name, _ = QFileDialog.getSaveFileName(self, "Record to", self.path.text() or str(self.data_dir),
                                              "angvel recordings (*.h5)")
        if name:
            p = Path(name)
            self.path.setText(str(p if p.suffix else p.with_suffix(".h5")))
            self.data_dir = p.parent
            self.record.setChecked(True)

    def record_path(self) -> Path | None:
        """The file to record to, or None when recording is off."""
        if not self.record.isChecked():
            return None
        txt = self.path.text().strip()
        return Path(txt) if txt else default_record_name(self.data_dir)

    def next_record_name(self) -> None:
        """After a recorded run: propose a new file name in the same directory."""
        cur = Path(self.path.text().strip() or self.data_dir)
        self.path.setText(str(default_record_name(cur.parent if cur.suffix else cur)))

    def set_running(self, state: str) -> None:
        """Enable what the run state allows (idle/stopped/failed, starting, running, stopping)."""
        idle = state in ("idle", "stopped", "failed")
        self.start_button.setEnabled(idle)
        self.stop_button.setEnabled(state in ("running", "starting"))
        for w in (self.preset, self.model, self.rate, self.path, self.browse):
            w.setEnabled(idle)
