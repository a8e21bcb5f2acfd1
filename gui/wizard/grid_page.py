"""Page 2: the run grid — R, φ, the D and Ω ranges with their counts, the DMD frame rate and
the DAQ rate, with the paper's grid as a preset.

Every edit is checked live by :func:`angvel.gui.wizard.grid_fields.check_grid`, i.e. by
:func:`angvel.instrument.validate.run.plan_runs`' own checks (empty range, Ω too fast for fs,
trajectory off the DMD, rates the averaging cannot use), on the compute thread after a short
pause in typing; Next is enabled only for the grid that was last checked and passed.
"""

from __future__ import annotations

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import (
    QDoubleSpinBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QLabel,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWizardPage,
)

from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.grid_fields import GridFields, RangeSpec, check_grid
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel

#: Pause after the last edit before the grid is checked, ms.
CHECK_DELAY_MS = 200


def _spin(lo: float, hi: float, decimals: int, suffix: str) -> QDoubleSpinBox:
    w = QDoubleSpinBox()
    w.setRange(lo, hi)
    w.setDecimals(decimals)
    w.setSuffix(suffix)
    w.setKeyboardTracking(False)  # check the number typed, not every keystroke of it
    return w


class _RangeRow:
    """lo, hi and count spin boxes of one range."""

    def __init__(self, lo: float, hi: float, decimals: int, suffix: str) -> None:
        self.lo = _spin(lo, hi, decimals, suffix)
        self.hi = _spin(lo, hi, decimals, suffix)
        self.count = QSpinBox()
        self.count.setRange(0, 10_000)
        self.count.setKeyboardTracking(False)

    def value(self) -> RangeSpec:
        return RangeSpec(self.lo.value(), self.hi.value(), self.count.value())

    def set(self, r: RangeSpec) -> None:
        self.lo.setValue(r.lo)
        self.hi.setValue(r.hi)
        self.count.setValue(r.count)

    def widgets(self):
        return (self.lo, self.hi, self.count)


class GridPage(QWizardPage):
    """The (D, Ω) grid and the rates, checked live (module docstring)."""

    def __init__(self, state: WizardState) -> None:
        super().__init__()
        self.state = state
        self.setTitle("2 · The run grid")
        self.setSubTitle("Every (D, Ω) pair is one run at fixed R and φ. Each video is built and checked as you edit.")
        self._generation = 0
        self._checked_generation = -1
        self._filling = False

        self.R = _spin(1.0, 1e6, 2, " px")
        self.phi = _spin(-10.0, 10.0, 4, " rad")
        self.D = _RangeRow(-1e6, 1e6, 2, " px")
        self.omega = _RangeRow(-1e7, 1e7, 2, " rad/s")
        self.frame_rate = _spin(1e-3, 1e6, 3, " Hz")
        self.daq_rate = _spin(1.0, 1e8, 0, " Hz")
        self.paper_button = QPushButton("Paper grid")
        self.paper_button.setToolTip("R = 1200 px, φ = 0, 10 D in 1150–1305 px × 7 Ω in 223–655 rad/s (paper Sec. 3.2)")

        orbit = QFormLayout()
        orbit.addRow("Orbit radius R", self.R)
        orbit.addRow("Orbit centre angle φ", self.phi)
        ranges = QGridLayout()
        for col, head in enumerate(("", "from", "to", "count")):
            ranges.addWidget(QLabel(f"<b>{head}</b>"), 0, col)
        for row, (name, r) in enumerate((("Orbit centre distance D", self.D), ("Angular velocity Ω", self.omega)), start=1):
            ranges.addWidget(QLabel(name), row, 0)
            for col, w in enumerate(r.widgets(), start=1):
                ranges.addWidget(w, row, col)
        rates = QFormLayout()
        rates.addRow("DMD frame rate", self.frame_rate)
        rates.addRow("DAQ sample rate", self.daq_rate)
        box = QGroupBox("Timing")
        box.setLayout(rates)

        self.summary = QLabel()
        self.summary.setWordWrap(True)
        self.message = MessageLabel()
        layout = QVBoxLayout(self)
        layout.addWidget(self.paper_button)
        layout.addLayout(orbit)
        layout.addLayout(ranges)
        layout.addWidget(box)
        layout.addWidget(self.summary)
        layout.addWidget(self.message)
        layout.addStretch(1)

        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(CHECK_DELAY_MS)
        self._timer.timeout.connect(self._submit_check)
        self.set_fields(state.fields)
        for w in (self.R, self.phi, self.frame_rate, self.daq_rate, *self.D.widgets(), *self.omega.widgets()):
            w.valueChanged.connect(self._edited)
        self.paper_button.clicked.connect(self.use_paper_grid)
        state.compute.signals.done.connect(self._job_done)
        state.scene_changed.connect(self._edited)

    # -- Qt -----------------------------------------------------------------------------------------

    def initializePage(self) -> None:  # noqa: N802 (Qt's name)
        """Check the grid as it is when the page is shown."""
        self._edited()

    def isComplete(self) -> bool:  # noqa: N802
        """Next needs the current fields to have passed the check."""
        c = self.state.check
        return c is not None and c.ok and self._checked_generation == self._generation

    @property
    def checking(self) -> bool:
        """True while an edit waits for its check."""
        return self._checked_generation != self._generation

    # -- fields ---------------------------------------------------------------------------------------

    def fields(self) -> GridFields:
        """The fields as they are now."""
        return GridFields(self.R.value(), self.phi.value(), self.D.value(), self.omega.value(),
                          self.frame_rate.value(), self.daq_rate.value())

    def set_fields(self, f: GridFields) -> None:
        """Fill every field (one check afterwards)."""
        self._filling = True
        try:
            self.R.setValue(f.R)
            self.phi.setValue(f.phi)
            self.D.set(f.D)
            self.omega.set(f.omega)
            self.frame_rate.setValue(f.frame_rate_hz)
            self.daq_rate.setValue(f.daq_rate_hz)
        finally:
            self._filling = False
        self._edited()

    def use_paper_grid(self) -> None:
        """The paper's grid, at the rig's frame rate."""
        self.set_fields(GridFields.paper(self.state.default_frame_rate_hz))

    # -- checking ---------------------------------------------------------------------------------------

    def _edited(self, *_: object) -> None:
        if self._filling:
            return
        self._generation += 1
        self.state.fields = self.fields()
        self.message.info("checking…")
        self.completeChanged.emit()
        self._timer.start()

    def _submit_check(self) -> None:
        scene = self.state.scene
        if scene is None:
            self.message.info("waiting for the scene (page 1)…")
            return
        generation, fields, settings = self._generation, self.state.fields, self.state.settings()
        self.state.compute.submit(f"grid-check:{generation}", lambda report: check_grid(fields, scene, settings))

    def _job_done(self, result: JobResult) -> None:
        if not result.tag.startswith("grid-check:"):
            return
        generation = int(result.tag.split(":", 1)[1])
        if generation != self._generation:
            return  # an older edit's check: the newer one is on its way
        self._checked_generation = generation
        if not result.ok:
            self.state.check = None
            self.message.error(result.error)
        else:
            check = result.value
            self.state.check = check
            if check.ok:
                f = self.state.fields
                frames = check.frames
                play = sum(frames) / f.frame_rate_hz
                self.summary.setText(
                    f"{len(check.grid.D)} D × {len(check.grid.omega)} Ω = <b>{len(frames)} runs</b>, "
                    f"{min(frames)}–{max(frames)} frames each ({sum(frames)} in all); "
                    f"play-out {play:.4g} s of rig time at {f.frame_rate_hz:g} Hz."
                )
                self.message.ok("grid OK")
            else:
                self.summary.setText("")
                self.message.error(check.message)
        self.state.grid_changed.emit()
        self.completeChanged.emit()
