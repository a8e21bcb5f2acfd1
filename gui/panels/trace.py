"""The live trace: a scrolling window of the photodetector signal with the detected bursts.

Data arrive as min/max bins (:mod:`angvel.gui.decimate`; one bin per pixel column), so a frame
draws ~2 points per column whatever the sample rate. All shapes are Qt path items built once per frame (:mod:`angvel.gui.paths`), painted by Qt alone.
Bursts are marked by shaded bands along the top of the plot over
their lit core — accepted green, rejected / skipped red — each colour one filled curve built
with numpy (one path per colour per frame, not one item per burst). Everything is bounded:
:class:`~angvel.gui.decimate.TraceHistory` holds one window of bins and a deque the latest bursts.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from PySide6.QtWidgets import QVBoxLayout, QWidget

from angvel.gui.decimate import TraceBins, TraceHistory
from angvel.gui.paths import fixed_plot, line_item, path_item, polyline, rectangles
from angvel.instrument.acquire.results import LiveResult

#: Height of the burst bands, as a fraction of the plot's height (drawn along its top).
BAND_FRACTION = 0.12
#: Bursts remembered for marking (a few seconds at a few hundred bursts/s).
MAX_MARKED_BURSTS = 2048


class TracePanel(QWidget):
    """The scrolling trace. ``seconds``: window length (s); ``columns``: bins in the window."""

    def __init__(self, seconds: float = 4.0, columns: int = 1000, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.seconds = float(seconds)
        self.columns = int(columns)
        self.history = TraceHistory(self.columns)
        self.seconds_per_bin = self.seconds / self.columns
        self._bursts: deque[tuple[float, float, bool]] = deque(maxlen=MAX_MARKED_BURSTS)
        self._dirty = False
        self._y = (0.0, 1.0)
        self.t_now = 0.0
        # a fixed x axis (time before the newest sample) — the axis is not re-laid out and
        # its labels not redrawn every frame, which is most of the cost of a scrolling plot;
        # no SI prefix on the left: the simulated scale reaches 10³
        self.plot = fixed_plot("signal", "time before now (s)", "detector (V)")
        self.plot.setMouseEnabled(x=False, y=True)
        self.plot.setXRange(-self.seconds, 0.0, padding=0)
        self.accepted_band = path_item((60, 220, 110, 150), z=-1)
        self.rejected_band = path_item((255, 70, 70, 170), z=-1)
        self.curve = line_item((70, 140, 255), z=1)
        for item in (self.accepted_band, self.rejected_band, self.curve):
            self.plot.addItem(item)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plot)

    def reset(self, seconds_per_bin: float) -> None:
        """Start a new run: forget the trace and the bursts."""
        self.history.clear()
        self._bursts.clear()
        self.seconds_per_bin = float(seconds_per_bin)
        self._dirty = True

    def add_bins(self, bins: TraceBins | None) -> None:
        """Append new min/max bins."""
        if bins is not None and bins.n:
            self.history.extend(bins)
            self._dirty = True

    def add_results(self, results: tuple[LiveResult, ...], fs: float) -> None:
        """Mark the bursts of new results (their lit core, s)."""
        for r in results:
            b = r.burst
            self._bursts.append((b.core_start / fs, b.core_stop / fs, r.accepted))
        if results:
            self._dirty = True

    @property
    def n_marked(self) -> int:
        """Bursts currently remembered for marking."""
        return len(self._bursts)

    def render(self) -> bool:
        """Redraw if anything changed; True if it did."""
        if not self._dirty:
            return False
        self._dirty = False
        x, y = self.history.envelope(self.seconds_per_bin)
        if x.size == 0:
            self.curve.setPath(polyline(x, y))
            return True
        t1 = float(x[-1]) + self.seconds_per_bin  # run time of the right edge, s
        t0 = t1 - self.seconds
        self.t_now = t1
        keep = x >= t0  # stay inside the view: a shape that reaches past it makes the axes repaint too
        self.curve.setPath(polyline(x[keep] - t1, y[keep]))
        lo, hi = float(np.min(y)), float(np.max(y))
        span = max(hi - lo, 1e-6)
        lo, hi = lo - 0.05 * span, hi + 0.08 * span
        # change the y range only when the data leave it or shrink a lot: a stable axis is
        # cheaper to draw and easier to read
        ylo, yhi = self._y
        if lo < ylo or hi > yhi or (hi - lo) < 0.5 * (yhi - ylo):
            self._y = (lo, hi)
            self.plot.setYRange(lo, hi, padding=0)
        self._draw_bands(t0, t1, self._y[0], self._y[1])
        return True

    def _draw_bands(self, t0: float, t1: float, lo: float, hi: float) -> None:
        marks = [(a - t1, b - t1, ok) for a, b, ok in self._bursts if b >= t0]
        for item, accepted in ((self.accepted_band, True), (self.rejected_band, False)):
            spans = np.array([(a, b) for a, b, ok in marks if ok is accepted], dtype=np.float64).reshape(-1, 2)
            # at least ~3 pixel columns wide, so a 2 ms burst stays visible in a 4 s window
            mid = spans.mean(axis=1)
            half = np.maximum(0.5 * (spans[:, 1] - spans[:, 0]), 1.5 * self.seconds / self.columns)
            spans = np.clip(np.column_stack([mid - half, mid + half]), -self.seconds, 0.0)
            # one path of rectangles per colour, painted by Qt alone (angvel.gui.paths)
            # a strip along the top, not the full height: far fewer pixels to blend per frame
            inset = 0.002 * (hi - lo)
            item.setPath(rectangles(spans[:, 0], spans[:, 1], hi - BAND_FRACTION * (hi - lo), hi - inset))
