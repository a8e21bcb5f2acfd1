"""Acquisition controls: start / stop, record to file (a file dialog; a default name in the
data directory), fitter preset, Ω model and DAQ sample rate. Emits requests; the window
turns them into a :class:`~angvel.gui.engine.RunSpec`.
"""

from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QHBoxLayout,
                               QLineEdit, QPushButton, QWidget)

from angvel.instrument.acquire.model import MODEL_NAMES, trained_preset_of
from angvel.instrument.signal.presets import PRESETS


def default_record_name(directory: Path) -> Path:
    """A new file name in ``directory``: ``angvel-YYYYmmdd-HHMMSS.h5`` (local time)."""
    return Path(directory) / time.strftime("angvel-%Y%m%d-%H%M%S.h5")


class ControlsPanel(QWidget):
    """The controls (see the module docstring)."""

    startRequested = Signal()
    stopRequested = Signal()

    def __init__(self, data_dir: Path, parent: QWidget | None = None) -> None:
        super().__init__(parent)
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
        form.addRow("sample rate", self.rate)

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
