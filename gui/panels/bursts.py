"""The latest bursts: the newest (or a chosen) burst with its multi-Gaussian fit drawn over
it — each Gaussian shaded from the fitted offset, as in paper Fig. 4 — and a table of the
latest bursts with their verdict, Ω ± σ_Ω, and the rejection reason of those rejected.

Bounded: the panel keeps the last :data:`KEEP` results; the plot is redrawn only when the
shown burst changes, the table at most :data:`TABLE_HZ` times a second.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from PySide6.QtGui import QFontDatabase
from PySide6.QtWidgets import QCheckBox, QGraphicsPathItem, QGridLayout, QPlainTextEdit, QVBoxLayout, QWidget

from angvel.gui.panels.elided import NBSP, ElidedLabel
from angvel.gui.paths import area, fixed_plot, line_item, path_item, polyline
from angvel.instrument.acquire.results import LiveResult, flag_names

#: Results kept (and rows in the table).
KEEP = 12
#: Table refreshes per second at most.
TABLE_HZ = 4.0
#: Burst-plot refreshes per second at most: a new burst every 10 ms cannot be read anyway,
#: and each burst has its own axis ranges (redrawing the axes is the expensive part).
PLOT_HZ = 8.0
#: Gaussian shades (up to this many are drawn; the paper scene's l = 4 gives ≤ 8).
MAX_GAUSSIANS = 12
_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def describe_parts(r: LiveResult) -> tuple[str, str]:
    """(verdict, the rest): "accepted" and the fit, Ω ± σ_Ω and the flags when there are
    some; or the rejection ("rejected", …) and its reason."""
    if not r.accepted:
        return r.status.value, r.reason
    f = r.analysis.fit
    parts = [f"K = {f.n_gaussians}", f"R² = {f.r2:.3f}"] if f is not None else []
    if r.has_omega:
        omega = f"Ω = {r.omega:.0f} ± {r.omega_std:.0f} rad/s"
        if r.flags:
            omega += f" (flagged: {', '.join(flag_names(r.flags))})"
        parts.append(omega)
    return "accepted", ", ".join(parts)


def _keep_together(text: str) -> str:
    """Non-breaking spaces around "=", "±" and before units, so that "Ω = 801 ± 25 rad/s"
    never wraps inside."""
    for old in (" = ", " ± "):
        text = text.replace(old, old.replace(" ", NBSP))
    return text.replace(" rad/s", NBSP + "rad/s").replace(" s ", NBSP + "s ")


class BurstPanel(QWidget):
    """Latest bursts (see the module docstring)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fs = 1.0
        self.results: deque[LiveResult] = deque(maxlen=KEEP)
        self.shown: LiveResult | None = None
        self._plot_dirty = False
        self._table_dirty = False
        self._table_at = 0.0
        self._plot_at = 0.0
        self.plot = fixed_plot(None, "time in burst", "detector (V)", bottom_units="s")
        self._range = (0.0, 1.0, 0.0, 1.0)
        # Two fixed lines, elided (never cut) when the window is narrow: the burst and its
        # verdict beside "follow", then the fit and Ω across the panel. Fixed heights, so a
        # text change does not re-lay out the window (that repaints every plot).
        self.title = ElidedLabel("no burst yet")
        self.fit_line = ElidedLabel(wrap=True)
        self.shades: list[QGraphicsPathItem] = []
        for k in range(MAX_GAUSSIANS):
            c = _COLOURS[k % len(_COLOURS)]
            item = path_item((*c, 70), outline=c)  # painted by Qt alone (angvel.gui.paths)
            item.setVisible(False)
            self.plot.addItem(item)
            self.shades.append(item)
        self.samples = line_item((200, 200, 200), z=2)
        self.model_curve = line_item((255, 255, 255), width=2, z=3)
        self.plot.addItem(self.samples)
        self.plot.addItem(self.model_curve)
        self.follow = QCheckBox("follow the latest burst")
        self.follow.setChecked(True)
        # a fixed-size text list, not a table: one text change per refresh, no re-layout
        self.table = QPlainTextEdit()
        self.table.setReadOnly(True)
        self.table.setLineWrapMode(QPlainTextEdit.LineWrapMode.NoWrap)
        self.table.setFont(QFontDatabase.systemFont(QFontDatabase.SystemFont.FixedFont))
        top = QGridLayout()
        top.setVerticalSpacing(0)
        top.addWidget(self.title, 0, 0)
        top.addWidget(self.follow, 0, 1)
        top.addWidget(self.fit_line, 1, 0, 1, 2)
        top.setColumnStretch(0, 1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(top)
        lay.addWidget(self.plot, 3)
        lay.addWidget(self.table, 2)

    def reset(self, fs: float) -> None:
        """A new run at sample rate ``fs`` (Hz)."""
        self.fs = float(fs)
        self.results.clear()
        self._table_dirty = True

    def add_results(self, results: tuple[LiveResult, ...]) -> None:
        """New results (oldest first). Unticking "follow" freezes the plot on the burst shown."""
        if not results:
            return
        self.results.extend(results)
        self._table_dirty = True
        if self.follow.isChecked():
            # prefer the newest accepted burst (it has a fit to show); else the newest one
            acc = [r for r in results if r.analysis.fit is not None and r.analysis.fit.n_gaussians]
            self.show_result(acc[-1] if acc else results[-1])

    def show_result(self, r: LiveResult) -> None:
        """Show burst ``r`` in the plot (drawn at the next :meth:`render`)."""
        self.shown = r
        self._plot_dirty = True

    def render(self) -> bool:
        """Redraw what changed; True if anything was redrawn."""
        did = False
        now = time.monotonic()
        if self._plot_dirty and self.shown is not None and now - self._plot_at >= 1.0 / PLOT_HZ:
            self._plot_dirty = False
            self._plot_at = now
            self._draw(self.shown)
            did = True
        if self._table_dirty and now - self._table_at >= 1.0 / TABLE_HZ:
            self._table_dirty = False
            self._table_at = now
            self._fill_table()
            did = True
        return did

    def _draw(self, r: LiveResult) -> None:
        b = r.burst
        y = np.asarray(b.samples, dtype=np.float64)
        t = np.arange(y.size) / self.fs
        self.samples.setPath(polyline(t, y))
        f = r.analysis.fit
        if t.size:
            lo, hi = float(np.nanmin(y)), float(np.nanmax(y))
            if f is not None and f.n_gaussians:  # the components too (they may overshoot the data)
                lo = min(lo, float(f.offset + np.min(np.minimum(f.amplitude, 0.0))))
                hi = max(hi, float(f.offset + np.max(np.maximum(f.amplitude, 0.0))))
            self._fit_range(float(t[-1]), lo, hi)
        k = 0
        if f is not None and f.n_gaussians:
            tt = np.linspace(0.0, t[-1] if t.size else 0.0, 300)
            self.model_curve.setPath(polyline(tt, f.model(tt)))
            for a, m, s in zip(f.amplitude, f.centre, f.width):
                if k >= len(self.shades):
                    break
                item = self.shades[k]
                item.setPath(area(tt, f.offset + a * np.exp(-(((tt - m) / s) ** 2)), float(f.offset)))
                item.setVisible(True)
                k += 1
        else:
            self.model_curve.setPath(polyline(np.zeros(0), np.zeros(0)))
        for item in self.shades[k:]:
            item.setVisible(False)
        verdict, rest = describe_parts(r)
        head = f"burst #{r.sequence} at t = {b.start / self.fs:.3f} s — {verdict}"
        self.title.setText(_keep_together(head))
        self.fit_line.setText(_keep_together(rest))
        whole = f"{head}: {rest}" if rest else head
        self.title.set_tooltip(whole)
        self.fit_line.set_tooltip(whole)

    def _fit_range(self, t1: float, lo: float, hi: float) -> None:
        # keep the axes while the new burst fits well in them: re-ranging redraws the axes
        x1, _, ylo, yhi = self._range
        pad = 0.05 * max(hi - lo, 1e-9)
        lo, hi = lo - pad, hi + pad
        fits = t1 <= x1 and lo >= ylo and hi <= yhi
        snug = t1 > 0.6 * x1 and (hi - lo) > 0.6 * (yhi - ylo)
        if not (fits and snug):
            self._range = (0.0, t1 * 1.1, lo, hi)
            self.plot.setRange(xRange=(0.0, t1 * 1.1), yRange=(lo, hi), padding=0)

    def table_lines(self) -> list[str]:
        """The list as shown: newest first, one line per burst."""
        out = [f"{'#':>6} {'t (s)':>9} {'Ω ± σ_Ω (rad/s)':>16}  verdict / reason"]
        for r in reversed(self.results):
            om = f"{r.omega:.0f} ± {r.omega_std:.0f}" if r.has_omega else "—"
            if not r.accepted:
                why = f"{r.status.value}: {r.reason}"
            else:
                why = "flagged: " + ", ".join(flag_names(r.flags)) if r.flags else "accepted"
            out.append(f"{r.sequence:>6} {r.burst.start / self.fs:>9.3f} {om:>16}  {why}")
        return out

    def _fill_table(self) -> None:
        self.table.setPlainText("\n".join(self.table_lines()))
