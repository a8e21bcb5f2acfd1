"""A borderless full-screen Qt window that shows a frame pixel for pixel, and proves it.

:class:`PixelExactDisplay` puts a frameless, always-on-top, full-screen window on one screen
(by name or index) and paints an 8-bit gray or 24-bit RGB frame at one frame pixel per
*device* pixel: no scaling, no smoothing, no colour conversion (composition mode Source).
After every :meth:`~PixelExactDisplay.show` it reads the window back (``QScreen.grabWindow``,
falling back to ``QWidget.grab``) and compares it with the frame bit for bit; a difference
raises :class:`~angvel.drivers.display.errors.DisplayVerificationError`.

High-DPI (SLM facts Sec. 3, pitfall 2): before Qt starts, ``QT_ENABLE_HIGHDPI_SCALING=0``
is set (unless the user set it) so that one logical px is one device px; if an application
already exists, or a platform forces a devicePixelRatio ≠ 1, the frame image is given the
window's ratio so that it still maps 1:1 onto device pixels, and the screen's size in device
pixels must equal the frame's.

A *sink* (:data:`ScreenSink`) stands for what is plugged into the screen's output: it is
given what the window shows, read back from it, with the time it was painted, after every
frame (and None when the window closes). A rig of simulated devices plugs its simulated SLM
panel and the emulated DLPC350's video input in there (:mod:`angvel.drivers.bench.coupled`).

What software cannot see: the GPU's output stage (gamma ramps, "limited range" HDMI 16–235,
dithering, pitfalls 4–5) happens after the window's backing store; check those once on the
bench (facts Sec. 3). PySide6 is imported lazily, so the core never needs Qt.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from angvel.drivers.display.errors import (
    DisplayBackendError,
    DisplayGeometryError,
    DisplayStateError,
    DisplayVerificationError,
)
from angvel.drivers.display.frames import as_display_frame, compare_frames, frame_size
from angvel.drivers.display.screens import ScreenInfo, describe_screens, select_screen

#: How long to wait for the window to be exposed and painted, s.
PAINT_TIMEOUT_S = 5.0

#: What is plugged into a screen's output: called with the (H, W, 3) RGB uint8 frame the
#: window shows (read back from it) and the host monotonic time (s) it was painted, or with
#: None when the window closes. It runs on the thread that shows the frame (the GUI thread),
#: so it must be quick.
ScreenSink = Callable[[np.ndarray | None, float], None]


def _qt() -> tuple[Any, Any, Any]:
    try:
        from PySide6 import QtCore, QtGui, QtWidgets
    except ImportError as exc:
        raise DisplayBackendError(
            "the pixel-exact display needs PySide6 (the 'gui' extra: pip install 'angvel[gui]')"
        ) from exc
    return QtCore, QtGui, QtWidgets


def qt_application() -> Any:
    """The running QApplication, or a new one started with high-DPI scaling off.

    Raises DisplayBackendError if PySide6 is absent or a non-widget application runs.
    """
    QtCore, QtGui, QtWidgets = _qt()
    app = QtWidgets.QApplication.instance()
    if app is None:
        # One logical px = one device px; must be set before the application exists.
        os.environ.setdefault("QT_ENABLE_HIGHDPI_SCALING", "0")
        QtGui.QGuiApplication.setHighDpiScaleFactorRoundingPolicy(
            QtCore.Qt.HighDpiScaleFactorRoundingPolicy.PassThrough
        )
        app = QtWidgets.QApplication([sys.argv[0] if sys.argv else "angvel"])
    elif not isinstance(app, QtWidgets.QApplication):
        raise DisplayBackendError("a Qt application without widgets is running; need a QApplication")
    return app


def _screen_info(index: int, screen: Any) -> ScreenInfo:
    g = screen.geometry()
    return ScreenInfo(index, screen.name(), g.x(), g.y(), g.width(), g.height(), screen.devicePixelRatio())


def list_screens() -> list[ScreenInfo]:
    """Every screen Qt knows, in Qt's order (starts a QApplication if needed)."""
    qt_application()
    _, QtGui, _ = _qt()
    return [_screen_info(i, s) for i, s in enumerate(QtGui.QGuiApplication.screens())]


@functools.cache
def _window_class() -> type:
    """The QWidget subclass that paints the frame (built on first use: Qt is lazy)."""
    QtCore, QtGui, QtWidgets = _qt()
    QWidget: Any = QtWidgets.QWidget  # a class only known at run time (PySide6 is imported lazily)

    class FrameWindow(QWidget):
        """Frameless window painting ``image`` at (0, 0) with composition mode Source."""

        def __init__(self) -> None:
            flags = QtCore.Qt.WindowType.FramelessWindowHint | QtCore.Qt.WindowType.WindowStaysOnTopHint
            super().__init__(None, flags)
            self.setAttribute(QtCore.Qt.WidgetAttribute.WA_OpaquePaintEvent, True)
            self.setAttribute(QtCore.Qt.WidgetAttribute.WA_NoSystemBackground, True)
            self.setCursor(QtCore.Qt.CursorShape.BlankCursor)
            self.setWindowTitle("angvel pixel-exact display")
            self.image: Any = None
            self.paints = 0

        def paintEvent(self, event: Any) -> None:  # noqa: N802 (Qt's name)
            painter = QtGui.QPainter(self)
            painter.setRenderHint(QtGui.QPainter.RenderHint.SmoothPixmapTransform, False)
            painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing, False)
            painter.setCompositionMode(QtGui.QPainter.CompositionMode.CompositionMode_Source)
            painter.fillRect(self.rect(), QtGui.QColor(0, 0, 0))
            if self.image is not None:
                painter.drawImage(QtCore.QPoint(0, 0), self.image)
            painter.end()
            self.paints += 1

    return FrameWindow


def _to_qimage(frame: np.ndarray, ratio: float) -> Any:
    _, QtGui, _ = _qt()
    h, w = frame.shape[:2]
    if frame.ndim == 2:
        img = QtGui.QImage(frame.data, w, h, w, QtGui.QImage.Format.Format_Grayscale8)
    else:
        img = QtGui.QImage(frame.data, w, h, 3 * w, QtGui.QImage.Format.Format_RGB888)
    img = img.copy()  # own the pixels: the numpy buffer may go away
    img.setDevicePixelRatio(ratio)
    return img


def _rgb_array(image: Any) -> np.ndarray:
    """(H, W, 3) uint8 of a QImage (any format)."""
    _, QtGui, _ = _qt()
    img = image.convertToFormat(QtGui.QImage.Format.Format_RGB888)
    h, w, bpl = img.height(), img.width(), img.bytesPerLine()
    buf = np.frombuffer(img.constBits(), dtype=np.uint8, count=img.sizeInBytes())
    return buf.reshape(h, bpl)[:, : 3 * w].reshape(h, w, 3).copy()


class PixelExactDisplay:
    """A full-screen window on one screen that shows frames 1:1 and verifies them.

    screen: name (as Qt reports it, e.g. "HDMI-1") or index in Qt's list; verify: read the
    window back after every frame; settle_s: wait after showing (the device's latency);
    sink: what is plugged into the screen (:data:`ScreenSink`), given every frame as read
    back. :attr:`shown_at` is the host monotonic time (s) the last frame was painted.
    Raises ScreenNotFoundError (listing the screens) on open if the screen does not exist.
    """

    def __init__(self, screen: str | int, *, verify: bool = True, settle_s: float = 0.0,
                 sink: ScreenSink | None = None) -> None:
        self.wanted = screen
        self.verify = bool(verify)
        self.settle_s = float(settle_s)
        self.sink = sink
        self._window: Any = None
        self._qscreen: Any = None
        self.screen: ScreenInfo | None = None
        self.frame: np.ndarray | None = None
        self.shown_at = 0.0

    # -- life -------------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True while the window exists."""
        return self._window is not None

    def open(self) -> ScreenInfo:
        """Create the window full-screen on the chosen screen (idempotent); returns the screen.

        Raises ScreenNotFoundError, DisplayBackendError, DisplayGeometryError (the window did
        not come up full-size on that screen).
        """
        if self._window is not None:
            assert self.screen is not None
            return self.screen
        app = qt_application()
        QtCore, QtGui, _ = _qt()
        qscreens = QtGui.QGuiApplication.screens()
        info = select_screen([_screen_info(i, s) for i, s in enumerate(qscreens)], self.wanted)
        qscreen = qscreens[info.index]
        win = _window_class()()
        win.setScreen(qscreen)
        win.setGeometry(qscreen.geometry())
        win.showFullScreen()
        self._window, self._qscreen, self.screen = win, qscreen, info
        try:
            self._wait_painted(0)
            g = win.geometry()
            if win.screen() is not qscreen and win.screen().name() != qscreen.name():
                raise DisplayGeometryError(
                    f"the window opened on screen {win.screen().name()!r}, not on {info.name!r}"
                )
            if (g.width(), g.height()) != (info.width, info.height):
                raise DisplayGeometryError(
                    f"the full-screen window on {info.name!r} is {g.width()}x{g.height()} logical px, "
                    f"the screen {info.width}x{info.height}"
                )
        except BaseException:
            self.close()
            raise
        del app
        return info

    def close(self) -> None:
        """Close the window (idempotent)."""
        win, self._window = self._window, None
        self.frame = None
        if win is not None:
            win.close()
            win.deleteLater()
            qt_application().processEvents()
            if self.sink is not None:
                self.sink(None, time.monotonic())

    def __enter__(self) -> "PixelExactDisplay":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- frames -----------------------------------------------------------------------------

    @property
    def device_pixel_ratio(self) -> float:
        """Device px per logical px of the window."""
        self._require_open()
        return float(self._window.devicePixelRatioF())

    def show(self, frame: np.ndarray) -> None:
        """Show ``frame`` ((H, W) gray or (H, W, 3) RGB uint8) 1:1 and, if ``verify``, check the
        read-back bit for bit.

        Raises DisplayFrameError (not uint8 gray/RGB), DisplayGeometryError (frame size ≠ the
        screen's size in device px), DisplayVerificationError (the read-back differs),
        DisplayStateError if closed.
        """
        self._require_open()
        f = as_display_frame(frame)
        assert self.screen is not None
        ratio = self.device_pixel_ratio
        device = (round(self.screen.width * ratio), round(self.screen.height * ratio))
        if frame_size(f) != device:
            raise DisplayGeometryError(
                f"frame is {f.shape[1]}x{f.shape[0]} px but screen {self.screen.name!r} is "
                f"{device[0]}x{device[1]} device px (devicePixelRatio {ratio:g}); set the screen "
                "to the device's native mode (no scaling, 'extend' not 'mirror')"
            )
        win = self._window
        win.image = _to_qimage(f, ratio)
        before = win.paints
        win.update()
        self._wait_painted(before)
        self.shown_at = time.monotonic()
        self.frame = f
        shown = self.read_back() if self.verify or self.sink is not None else None
        if self.sink is not None:
            self.sink(shown, self.shown_at)  # what the screen shows, even if it is not the frame
        if shown is not None and self.verify:
            mismatch = compare_frames(f, shown)
            if mismatch is not None:
                raise DisplayVerificationError(
                    f"screen {self.screen.name!r} does not show the frame bit for bit: {mismatch}"
                )
        if self.settle_s > 0:
            time.sleep(self.settle_s)

    def read_back(self) -> np.ndarray:
        """What the window shows, (H, W, 3) RGB uint8 in device pixels."""
        self._require_open()
        win = self._window
        pixmap = self._qscreen.grabWindow(win.winId())
        ratio = self.device_pixel_ratio
        want = (round(win.width() * ratio), round(win.height() * ratio))
        if pixmap.isNull() or (pixmap.width(), pixmap.height()) != want:
            pixmap = win.grab()
        return _rgb_array(pixmap.toImage())

    # -- machinery --------------------------------------------------------------------------

    def _require_open(self) -> None:
        if self._window is None:
            raise DisplayStateError(f"the display on screen {self.wanted!r} is not open")

    def _wait_painted(self, before: int) -> None:
        app = qt_application()
        deadline = time.monotonic() + PAINT_TIMEOUT_S
        while self._window.paints <= before:
            app.processEvents()
            if time.monotonic() > deadline:
                raise DisplayGeometryError(
                    f"the window on screen {self.wanted!r} was not painted within {PAINT_TIMEOUT_S:g} s "
                    f"(screens: {describe_screens(list_screens())})"
                )
            time.sleep(0.001)
