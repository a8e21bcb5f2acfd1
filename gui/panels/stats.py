"""Statistics: counts, acceptance, rates, overruns and lost samples from the session's status
snapshot, and the mean Ω with its Student-t confidence interval
(:func:`angvel.instrument.acquire.measure.student_t_interval`) over a chosen window — the last N
unflagged estimates or those of the last T seconds of run time — and, over the same window, the
flow's Ω (:mod:`angvel.instrument.regress.aggregate`: the mean corrected for the run's model's
response, its 95 % interval with the model's systematic uncertainty, and the χ² check against
one Ω).

The ``model`` row names the run's Ω model by its name and content hash (the status's ``model``
and ``model_sha256``: its card's name and the SHA-256 of its .onnx file), as
``default (sha256 1a2b3c4d5e6f)`` — the first :data:`HASH_SHOWN` hex digits, the whole hash in
the tooltip — while the run goes and after it ends, until the next run's status replaces it.

Bounded: estimates kept for the window are capped at :data:`MAX_KEPT`.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFontDatabase
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFormLayout, QHBoxLayout, QLabel, QSizePolicy, QSpinBox,
                               QWidget)

from angvel.gui.panels.elided import ElidedLabel
from angvel.instrument.acquire.measure import student_t_interval
from angvel.instrument.acquire.model import model_card_of
from angvel.instrument.acquire.results import LiveResult
from angvel.instrument.regress.aggregate import FlowAggregate, FlowOmega, ResponseCalibration

#: Estimates kept for the window.
MAX_KEPT = 20_000
#: Window modes.
MODE_LAST_N = "last N estimates"
MODE_LAST_T = "last T seconds"
#: Refreshes of the CI per second at most.
CI_HZ = 4.0
#: Hex digits of the model's SHA-256 shown in the ``model`` row (the tooltip has all 64).
HASH_SHOWN = 12
#: The ``model`` row before the first status of a run.
NO_RUN_YET = "— (no run yet)"
#: The ``model`` row for a run without an Ω model (``none``) or with a predictor of no identity.
NO_MODEL = "none (no Ω model: bursts are fitted, Ω is not estimated)"


def model_row(status: dict) -> tuple[str, str]:
    """The ``model`` row's text and tooltip for a status snapshot (:meth:`LiveSession.status`):
    ``"<name> (sha256 <first HASH_SHOWN hex>)"`` and the two lines ``Ω model <name>`` and
    ``SHA-256 <all 64 hex>``, or :data:`NO_MODEL` and "" when the status names no model (a
    name without a hash says so)."""
    name, digest = status.get("model"), status.get("model_sha256")
    if not name:
        return NO_MODEL, ""
    if not digest:
        return f"{name} (no content hash)", f"Ω model {name}\nthe status gives no SHA-256 of its file"
    return f"{name} (sha256 {digest[:HASH_SHOWN]})", f"Ω model {name}\nSHA-256 {digest}"


_ROWS = (("state", "run"), ("samples", "samples"), ("bursts", "bursts"), ("acceptance", "acceptance"),
         ("verdicts", "accepted/rejected/skipped"), ("loss", "overruns / lost samples"),
         ("latency", "latency p50 / p99"), ("recorder", "recording"))


class StatsPanel(QWidget):
    """Counters and the windowed mean Ω (see the module docstring). :attr:`windowChanged`
    fires when the user changes the window (for the settings)."""

    windowChanged = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fs = 1.0
        # (t s, Ω rad/s, σ_Ω rad/s), unflagged
        self.estimates: deque[tuple[float, float, float]] = deque(maxlen=MAX_KEPT)
        self.calibration: ResponseCalibration | None = None
        self._calibration_note: str | None = "no model"
        self.last_status: dict | None = None
        self._ci_dirty = False
        self._ci_at = 0.0
        self._body_dirty = False
        self.mode = QComboBox()
        self.mode.addItems([MODE_LAST_N, MODE_LAST_T])
        self.count = QSpinBox()
        self.count.setRange(2, MAX_KEPT)
        self.count.setValue(200)
        self.seconds = QDoubleSpinBox()
        self.seconds.setRange(0.5, 3600.0)
        self.seconds.setValue(30.0)
        self.seconds.setSuffix(" s")
        for w in (self.mode, self.count, self.seconds):
            sig = w.currentIndexChanged if isinstance(w, QComboBox) else w.valueChanged
            sig.connect(self._window_changed)
        win = QHBoxLayout()
        win.addWidget(self.mode)
        win.addWidget(self.count)
        win.addWidget(self.seconds)
        # one label for all counters: one text change and one repaint per update, and a fixed
        # size so a change never re-lays out the window (that would repaint every plot)
        self.mean = QLabel("—")
        self.mean.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        # the run's Ω model by name and hash: one line, elided, the whole hash in its tooltip
        self.flow = ElidedLabel("—")
        self.model = ElidedLabel(NO_RUN_YET)
        self.body = QLabel("—")
        self.body.setFont(QFontDatabase.systemFont(QFontDatabase.SystemFont.FixedFont))
        self.body.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop)
        self.body.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.body.setFixedHeight(self.body.fontMetrics().lineSpacing() * (len(_ROWS) + 1))
        self.values: dict[str, str] = {k: "—" for k, _ in _ROWS}
        form = QFormLayout(self)
        form.addRow("window", win)
        form.addRow("mean Ω (95 % CI)", self.mean)
        form.addRow("flow Ω (95 %)", self.flow)
        form.addRow("model", self.model)
        form.addRow(self.body)
        self._sync_mode()

    def _window_changed(self, *_: object) -> None:
        self._sync_mode()
        self._ci_dirty = True
        self._ci_at = 0.0
        self.windowChanged.emit()

    def _sync_mode(self) -> None:
        by_n = self.mode.currentText() == MODE_LAST_N
        self.count.setVisible(by_n)
        self.seconds.setVisible(not by_n)

    def reset(self, fs: float, model: str | None = None) -> None:
        """A new run at ``fs`` (Hz) with Ω model ``model`` (a model spec; its card's response
        calibrates the flow's Ω; None or "none": not calibrated)."""
        self.fs = float(fs)
        self.estimates.clear()
        card = model_card_of(model) if model and model != "none" else None
        self.calibration = ResponseCalibration.from_card(card) if card is not None else None
        self._calibration_note = (None if self.calibration is not None else
                                  "no model card" if card is None else "the model's card has no held-out evaluation")
        self._ci_dirty = True

    def add_results(self, results: tuple[LiveResult, ...]) -> None:
        """Keep the unflagged estimates of new results."""
        for r in results:
            if r.has_omega and not r.flags:
                self.estimates.append((r.burst.start / self.fs, float(r.omega), float(r.omega_std)))
                self._ci_dirty = True

    def _window(self) -> np.ndarray:
        """The (t, Ω, σ_Ω) rows in the chosen window."""
        if not self.estimates:
            return np.zeros((0, 3))
        a = np.array(self.estimates, dtype=np.float64)
        if self.mode.currentText() == MODE_LAST_N:
            return a[-int(self.count.value()):]
        t_end = a[-1, 0]
        return a[a[:, 0] >= t_end - float(self.seconds.value())]

    def window_values(self) -> np.ndarray:
        """The Ω values (rad/s) in the chosen window."""
        return self._window()[:, 1]

    def window_flow(self, w: np.ndarray | None = None) -> FlowOmega | None:
        """The flow's Ω over the chosen window (None without an estimate); ``w``: the window's
        rows if already taken."""
        w = self._window() if w is None else w
        agg = FlowAggregate()
        agg.extend(w[:, 1], w[:, 2])
        return agg.result(self.calibration, self._calibration_note)

    def set_status(self, st: dict) -> None:
        """Show a status snapshot (:meth:`LiveSession.status`)."""
        self.last_status = st
        text, tip = model_row(st)
        self.model.setText(text)
        self.model.set_tooltip(tip)
        L = self.values
        d = st["daq"]
        L["state"] = f"{st['state']}, {st['elapsed_s']:.1f} s"
        L["samples"] = f"{d['samples']:,} at {d['sample_rate_hz'] / 1e3:.1f} kS/s (fs {d['fs_hz'] / 1e3:g} kHz)"
        p = st.get("processing")
        if p:
            L["bursts"] = f"{p['bursts']:,} ({st['rates']['bursts_per_s']:.1f}/s)"
            L["acceptance"] = f"{100 * p['acceptance']:.1f} %"
            L["verdicts"] = f"{p['accepted']} / {p['rejected']} / {p['skipped_overload'] + p['skipped_stopped']}"
            if p["latency_p50_s"] is not None:
                L["latency"] = f"{1e3 * p['latency_p50_s']:.0f} / {1e3 * p['latency_p99_s']:.0f} ms"
        L["loss"] = f"{st['overruns']} / {st['lost_samples']:,}"
        rec = st.get("recorder")
        L["recorder"] = "off" if not rec else f"{rec['state']}: {Path(rec['path'] or '').name} ({rec['bytes'] / 2**20:.1f} MiB)"
        self._body_dirty = True

    def text(self) -> str:
        """The counters as shown (for tests and logs)."""
        return "\n".join(f"{label:<26} {self.values[k]}" for k, label in _ROWS)

    def render(self) -> bool:
        """Show the latest counters and recompute the windowed mean Ω if needed (at most
        :data:`CI_HZ` per s)."""
        if self._body_dirty:
            self._body_dirty = False
            self.body.setText(self.text())
        now = time.monotonic()
        if not self._ci_dirty or now - self._ci_at < 1.0 / CI_HZ:
            return False
        self._ci_dirty = False
        self._ci_at = now
        w = self._window()  # once per render: both rows read it
        ci = student_t_interval(w[:, 1])
        if ci is None:
            self.mean.setText("— (no unflagged estimate in the window)")
        elif ci.low is None:
            self.mean.setText(f"{ci.mean:.1f} rad/s (n = {ci.n}; the CI needs 2)")
        else:
            self.mean.setText(f"{ci.mean:.1f} rad/s  [{ci.low:.1f}, {ci.high:.1f}]  n = {ci.n}")
        self.flow.setText(flow_text(self.window_flow(w)))
        return True


def flow_text(f: FlowOmega | None) -> str:
    """The ``flow Ω`` row: the flow's Ω with its interval and half-width, whether it is
    calibrated, and the χ² verdict."""
    if f is None:
        return "—"
    if f.low is None or f.high is None:
        return f"{f.omega:.1f} rad/s (n = {f.n}; the interval needs 2)"
    cal = f"calibrated, sys ±{100 * (f.systematic_rel or 0):.1f} %" if f.calibrated else "not calibrated"
    chi = ""
    if f.chi2 is not None and f.dof:
        chi = f", χ²/dof {f.chi2 / f.dof:.2f}" + ("" if f.consistent else " — NOT one Ω")
    return f"{f.omega:.1f} rad/s  [{f.low:.1f}, {f.high:.1f}]  ±{100 * (f.half_width_rel or 0):.1f} %  ({cal}{chi})"
