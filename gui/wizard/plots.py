"""Drawing helpers of the wizard: a measured-over-simulated burst plot (pyqtgraph) and a
DMD frame as an image.

Plots follow the report's figure (paper Fig. 3b–d): each burst normalised to its maximum,
against frame number; measured solid, simulated dashed.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QImage, QPixmap

MEASURED_PEN = pg.mkPen((20, 90, 200), width=2)
SIMULATED_PEN = pg.mkPen((200, 60, 40), width=2, style=Qt.PenStyle.DashLine)


def normalized(values: np.ndarray) -> np.ndarray:
    """``values`` / max |values| (unchanged if all zero)."""
    v = np.asarray(values, dtype=np.float64)
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    return v / peak if peak > 0 else v


class BurstPlot(pg.PlotWidget):
    """A plot of a measured burst over its simulation (either may be absent)."""

    def __init__(self, title: str = "", parent=None) -> None:
        super().__init__(parent=parent, background="w")
        self.setTitle(title, color="k")
        self.setLabel("bottom", "frame")
        self.setLabel("left", "normalised burst")
        self.addLegend(offset=(-10, 10))
        self.simulated = self.plot([], [], pen=SIMULATED_PEN, name="simulated", skipFiniteCheck=True)
        self.measured = self.plot([], [], pen=MEASURED_PEN, name="measured", skipFiniteCheck=True)
        self.setMinimumHeight(180)
        # Fixed ranges, set once per burst: with auto-range every update re-lays the axes,
        # which is most of the cost of a repaint (and the GUI thread shares the GIL with the run).
        self.disableAutoRange()
        self.setYRange(-0.05, 1.05, padding=0)
        self._n = 0

    def set_frames(self, n: int) -> None:
        """Fix the frame axis at 0 … ``n`` − 1 (e.g. the longest burst of a grid): later bursts
        up to that long are drawn without moving the axis."""
        if n > 0 and n != self._n:
            self._n = n
            self.setXRange(0, n - 1, padding=0.01)

    def show_bursts(self, measured: np.ndarray | None, simulated: np.ndarray | None, title: str = "",
                    keep_range: bool = False) -> None:
        """Draw both bursts, each normalised to its maximum, against frame number; the frame
        axis follows the burst's length unless ``keep_range`` (then it only grows)."""
        n = 0
        for curve, values in ((self.measured, measured), (self.simulated, simulated)):
            if values is None:
                curve.setData([], [])
            else:
                v = normalized(values)
                curve.setData(np.arange(v.size), v)
                n = max(n, v.size)
        if n and (n > self._n or (n != self._n and not keep_range)):
            self.set_frames(n)
        if title:
            self.setTitle(title, color="k")

    def curve_lengths(self) -> tuple[int, int]:
        """(measured, simulated) points drawn — for tests."""
        return (len(self.measured.getData()[0] or []), len(self.simulated.getData()[0] or []))


def frame_gray(frame: np.ndarray, beam: np.ndarray | None = None, pool: int = 4) -> np.ndarray:
    """A binary DMD frame (mirror rows × columns, bool) as a uint8 gray image: mirrors on in
    white over the beam's intensity in gray (0..0.6 of white), reduced ``pool``-fold by the
    maximum so a small disc stays visible. Columns are doubled first: on the diamond lattice
    the column pitch is twice the row pitch, so this keeps the physical aspect. Pure numpy
    (made on a worker thread)."""
    img = np.zeros(frame.shape, dtype=np.float64)
    if beam is not None:
        img = 0.6 * np.clip(beam, 0.0, 1.0)
    img = np.where(frame, 1.0, img)
    img = np.repeat(img, 2, axis=1)
    h, w = (img.shape[0] // pool) * pool, (img.shape[1] // pool) * pool
    img = img[:h, :w].reshape(h // pool, pool, w // pool, pool).max(axis=(1, 3))
    return np.ascontiguousarray(np.rint(img * 255.0).astype(np.uint8))


def gray_pixmap(gray: np.ndarray) -> QPixmap:
    """A 2-D uint8 image as a pixmap (GUI thread)."""
    gray = np.ascontiguousarray(gray, dtype=np.uint8)
    qimg = QImage(gray.data, gray.shape[1], gray.shape[0], gray.strides[0], QImage.Format.Format_Grayscale8)
    return QPixmap.fromImage(qimg.copy())  # copy: the numpy buffer goes away
