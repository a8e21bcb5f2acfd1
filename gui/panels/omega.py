"""Ω estimates over time, with ±σ_Ω error bars (flagged estimates marked apart: orange
crosses), and a histogram of the unflagged ones.

Bounded: the last :data:`MAX_POINTS` estimates are kept (a deque); redrawn only when new
estimates arrived, at most once per display frame.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from PySide6.QtGui import QPainterPath
from PySide6.QtWidgets import QHBoxLayout, QWidget

from angvel.gui.paths import boxes, crosses, fixed_plot, line_item, path_item, segments, steps
from angvel.instrument.acquire.results import LiveResult

#: Estimates kept and drawn.
MAX_POINTS = 1000
#: Histogram range (rad/s): the paper's training range 50–1040 rad/s, with a margin.
HIST_RANGE = (0.0, 1200.0)
HIST_BINS = 48
#: Redraws per second at most (an estimate arrives every ~10 ms at 100 bursts/s).
PLOT_HZ = 20.0
#: Ω axis range (rad/s); estimates outside are flagged by the model's range check anyway.
Y_RANGE = (0.0, 1300.0)
#: Width of the time axis (s); when the newest estimate passes its right edge the axis moves by half.
X_PAGE_S = 20.0


class OmegaPanel(QWidget):
    """Ω(t) with error bars and a histogram (see the module docstring)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fs = 1.0
        # (t s, Ω rad/s, σ_Ω rad/s, flagged)
        self.points: deque[tuple[float, float, float, bool]] = deque(maxlen=MAX_POINTS)
        self._dirty = False
        self._at = 0.0
        # fixed ranges, moved in pages: axes are redrawn when a page turns, not every frame
        self.plot = fixed_plot("Ω ± σ_Ω  (orange ×: flagged)", "run time (s)", "Ω (rad/s)")
        self.plot.setYRange(*Y_RANGE, padding=0)
        self._x_page = (0.0, X_PAGE_S)
        self.plot.setXRange(*self._x_page, padding=0)
        # Qt path items (angvel.gui.paths): painted by Qt alone, rebuilt only when estimates arrive
        self.errors = line_item((150, 150, 150, 170), z=1)
        self.ok = path_item((80, 150, 255, 230), z=2)
        self.flagged = line_item((255, 140, 0), width=2, z=3)
        for item in (self.errors, self.ok, self.flagged):
            self.plot.addItem(item)
        self.hist = fixed_plot("histogram (unflagged)", "Ω (rad/s)", "count", left_width=40)
        self.hist.setXRange(*HIST_RANGE, padding=0)
        self._hist_top = 10.0
        self.hist.setYRange(0, self._hist_top, padding=0)
        self._edges = np.linspace(*HIST_RANGE, HIST_BINS + 1)
        self.hist_curve = path_item((30, 90, 200, 120), outline=(30, 90, 200))  # painted by Qt alone
        self.hist.addItem(self.hist_curve)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plot, 3)
        lay.addWidget(self.hist, 2)

    def reset(self, fs: float) -> None:
        """A new run at ``fs`` (Hz)."""
        self.fs = float(fs)
        self.points.clear()
        self._dirty = True
        self._x_page = (0.0, X_PAGE_S)
        self.plot.setXRange(*self._x_page, padding=0)
        self._hist_top = 10.0
        self.hist.setYRange(0, self._hist_top, padding=0)

    def add_results(self, results: tuple[LiveResult, ...]) -> None:
        """Keep the estimates of new results (those with a finite Ω)."""
        for r in results:
            if r.has_omega:
                sd = r.omega_std if r.omega_std is not None and np.isfinite(r.omega_std) else 0.0
                self.points.append((r.burst.start / self.fs, float(r.omega), float(sd), bool(r.flags)))
                self._dirty = True

    @property
    def n_points(self) -> int:
        """Estimates currently kept."""
        return len(self.points)

    def render(self) -> bool:
        """Redraw if new estimates arrived; True if it did."""
        now = time.monotonic()
        if not self._dirty or now - self._at < 1.0 / PLOT_HZ:
            return False
        self._dirty = False
        self._at = now
        if not self.points:
            for item in (self.ok, self.flagged, self.errors):
                item.setPath(QPainterPath())
            self.hist_curve.setPath(steps(self._edges, np.zeros(HIST_BINS)))
            return True
        a = np.array(self.points, dtype=np.float64)
        t, w, s, fl = a[:, 0], a[:, 1], a[:, 2], a[:, 3] > 0
        if t[-1] > self._x_page[1]:
            start = t[-1] - 0.5 * X_PAGE_S
            self._x_page = (start, start + X_PAGE_S)
            self.plot.setXRange(*self._x_page, padding=0)
        # marker half-sizes in data units for ~3 px (the ranges are fixed between page turns)
        vb = self.plot.getViewBox()
        px, py = vb.viewPixelSize()
        hx, hy = 3.0 * px, 3.0 * py
        self.errors.setPath(segments(t, w - s, t, w + s))
        self.ok.setPath(boxes(t[~fl], w[~fl], hx, hy))
        self.flagged.setPath(crosses(t[fl], w[fl], 1.3 * hx, 1.3 * hy))
        counts, _ = np.histogram(w[~fl], bins=self._edges)
        self.hist_curve.setPath(steps(self._edges, counts))
        top = float(counts.max()) if counts.size else 0.0
        if top > self._hist_top or top < 0.3 * self._hist_top:
            self._hist_top = max(10.0, 1.5 * top)
            self.hist.setYRange(0, self._hist_top, padding=0)
        return True
