"""Pixel-exact display of SLM holograms (8-bit gray) and DMD video-port frames (24-bit RGB).

* :mod:`~drivers.display.frames` — frame checks and the bit-for-bit comparison (no Qt);
* :mod:`~drivers.display.screens` — screens as data, choice by name or index (no Qt);
* :mod:`~drivers.display.qt` — :class:`~drivers.display.qt.PixelExactDisplay`, the borderless
  full-screen Qt window (PySide6, the ``gui`` extra, imported only when used).

The SLM driver :class:`drivers.slm.qt_slm.QtSLM` and the DMD video port
:class:`drivers.dmd.qt_video.QtVideoPort` are built on it.
"""

from drivers.display.errors import (
    DisplayBackendError,
    DisplayError,
    DisplayFrameError,
    DisplayGeometryError,
    DisplayStateError,
    DisplayVerificationError,
    ScreenNotFoundError,
)
from drivers.display.frames import FrameMismatch, as_display_frame, compare_frames
from drivers.display.screens import ScreenInfo, describe_screens, select_screen

__all__ = [
    "DisplayBackendError",
    "DisplayError",
    "DisplayFrameError",
    "DisplayGeometryError",
    "DisplayStateError",
    "DisplayVerificationError",
    "FrameMismatch",
    "ScreenInfo",
    "ScreenNotFoundError",
    "as_display_frame",
    "compare_frames",
    "describe_screens",
    "select_screen",
]
