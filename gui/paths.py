"""Filled shapes drawn by Qt alone.

pyqtgraph's filled curves rebuild their fill path in Python on every paint; a
:class:`QGraphicsPathItem` holding a prebuilt :class:`QPainterPath` is painted entirely in
C++, so a filled shape costs the GUI thread nothing per frame beyond the one rebuild when its
data change (and no Python callback that must take the GIL from the engine's threads).
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QBrush, QColor, QPainterPath, QPen
from PySide6.QtWidgets import QGraphicsPathItem


def path_item(fill: tuple[int, ...], outline: tuple[int, ...] | None = None, z: float = 0.0) -> QGraphicsPathItem:
    """An empty filled path item: ``fill`` and ``outline`` are RGB(A) tuples (outline None:
    none); the outline is a hairline (1 px, cosmetic) (it does not scale with the view)."""
    item = QGraphicsPathItem()
    item.setBrush(QBrush(QColor(*fill)))
    if outline is None:
        item.setPen(QPen(pg.mkPen(None)))
    else:
        pen = QPen(QColor(*outline))
        pen.setCosmetic(True)
        pen.setWidth(0)  # a hairline: the raster engine's fast path
        item.setPen(pen)
    item.setZValue(z)
    return item


def rectangles(x0: np.ndarray, x1: np.ndarray, y0: float, y1: float) -> QPainterPath:
    """One path of rectangles [x0_i, x1_i] × [y0, y1] (each its own closed subpath)."""
    n = int(np.size(x0))
    if n == 0:
        return QPainterPath()
    xs = np.column_stack([x0, x0, x1, x1]).ravel()
    ys = np.tile(np.array([y0, y1, y1, y0], dtype=np.float64), n)
    connect = np.tile(np.array([1, 1, 1, 0], dtype=np.int32), n)  # 0: the next vertex starts a new subpath
    return pg.arrayToQPath(xs.astype(np.float64), ys, connect=connect)


def area(x: np.ndarray, y: np.ndarray, base: float) -> QPainterPath:
    """The closed area between the curve (x, y) and the level ``base``."""
    if np.size(x) < 2:
        return QPainterPath()
    xs = np.concatenate([[x[0]], x, [x[-1]]]).astype(np.float64)
    ys = np.concatenate([[base], y, [base]]).astype(np.float64)
    p = pg.arrayToQPath(xs, ys, connect="all")
    p.closeSubpath()
    return p


def steps(edges: np.ndarray, counts: np.ndarray) -> QPainterPath:
    """A histogram (bin ``edges``, ``counts``) as one closed area down to 0."""
    x = np.repeat(np.asarray(edges, dtype=np.float64), 2)[1:-1]
    y = np.repeat(np.asarray(counts, dtype=np.float64), 2)
    return area(x, y, 0.0)


def polyline(x: np.ndarray, y: np.ndarray, connect: str | np.ndarray = "all") -> QPainterPath:
    """A stroked polyline (for a :func:`line_item`); ``connect`` as for pyqtgraph."""
    if np.size(x) == 0:
        return QPainterPath()
    return pg.arrayToQPath(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), connect=connect)


def segments(x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> QPainterPath:
    """Separate line segments (x0_i, y0_i) → (x1_i, y1_i) in one path."""
    n = int(np.size(x0))
    if n == 0:
        return QPainterPath()
    xs = np.column_stack([x0, x1]).ravel().astype(np.float64)
    ys = np.column_stack([y0, y1]).ravel().astype(np.float64)
    return pg.arrayToQPath(xs, ys, connect="pairs")


def boxes(x: np.ndarray, y: np.ndarray, hx: float, hy: float) -> QPainterPath:
    """Small filled boxes of half-size (hx, hy) (data units) centred on the points."""
    n = int(np.size(x))
    if n == 0:
        return QPainterPath()
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    xs = np.column_stack([x - hx, x - hx, x + hx, x + hx]).ravel()
    ys = np.column_stack([y - hy, y + hy, y + hy, y - hy]).ravel()
    connect = np.tile(np.array([1, 1, 1, 0], dtype=np.int32), n)
    return pg.arrayToQPath(xs, ys, connect=connect)


def crosses(x: np.ndarray, y: np.ndarray, hx: float, hy: float) -> QPainterPath:
    """× marks of half-size (hx, hy) (data units) on the points (stroke them)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return segments(np.concatenate([x - hx, x - hx]), np.concatenate([y - hy, y + hy]),
                    np.concatenate([x + hx, x + hx]), np.concatenate([y + hy, y - hy]))


def line_item(colour: tuple[int, ...], width: int = 1, z: float = 0.0) -> QGraphicsPathItem:
    """An empty stroked (unfilled) path item with a cosmetic pen of ``width`` px (1: a hairline)."""
    item = QGraphicsPathItem()
    pen = QPen(QColor(*colour))
    pen.setCosmetic(True)
    pen.setWidth(0 if width <= 1 else width)  # width 0 = hairline: the raster engine's fast path
    item.setPen(pen)
    item.setBrush(QBrush())
    item.setZValue(z)
    return item


def cache_static_items(plot: pg.PlotWidget) -> None:
    """Let Qt cache the axes, the title and the view's background of ``plot`` as pixmaps:
    when only the data change, Qt repaints them from the cache in C++ instead of calling their
    Python ``paint`` (which would also have to take the GIL from the engine's threads)."""
    from PySide6.QtWidgets import QGraphicsItem

    item = plot.getPlotItem()
    statics = [item.getAxis(k) for k in ("left", "bottom", "top", "right")] + [item.titleLabel, item.getViewBox().background]
    for it in statics:
        if it is not None:
            it.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)


def fixed_plot(title: str | None, bottom: str, left: str, *, bottom_units: str | None = None,
               left_width: int = 52) -> pg.PlotWidget:
    """A plot for live data: no context menu or buttons, axis labels ``bottom``/``left``
    (``bottom_units`` lets pyqtgraph add SI prefixes), no auto-range (the caller sets ranges
    and moves them in steps), a fixed left-axis width (tick labels of any width cause no
    re-layout) and its static parts cached (:func:`cache_static_items`)."""
    plot = pg.PlotWidget(title=title) if title else pg.PlotWidget()
    plot.setMenuEnabled(False)
    plot.hideButtons()
    cache_static_items(plot)
    plot.setLabel("bottom", bottom, units=bottom_units)
    plot.setLabel("left", left)
    plot.enableAutoRange(False)
    plot.getAxis("left").setWidth(left_width)
    return plot
