"""Pixel-exact display of SLM holograms (8-bit gray) and DMD video-port frames (24-bit RGB).

* :mod:`~angvel.drivers.display.frames` — frame checks and the bit-for-bit comparison (no Qt);
* :mod:`~angvel.drivers.display.screens` — screens as data, choice by name or index (no Qt);
* :mod:`~angvel.drivers.display.qt` — :class:`~angvel.drivers.display.qt.PixelExactDisplay`, the borderless
  full-screen Qt window (PySide6, the ``gui`` extra, imported only when used).

The SLM driver :class:`angvel.drivers.slm.qt_slm.QtSLM` and the DMD video port
:class:`angvel.drivers.dmd.qt_video.QtVideoPort` are built on it.
"""

from angvel.drivers.display.errors import (
    DisplayBackendError,
    DisplayError,
    DisplayFrameError,
    DisplayGeometryError,
    DisplayStateError,
    DisplayVerificationError,
    ScreenNotFoundError,
)
from angvel.drivers.display.frames import FrameMismatch, as_display_frame, compare_frames
from angvel.drivers.display.screens import ScreenInfo, describe_screens, select_screen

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
