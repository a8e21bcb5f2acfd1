"""Errors of the pixel-exact display, rooted in :class:`angvel.instrument.errors.AngvelError`."""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError


class DisplayError(AngvelError):
    """Root of every display error."""


class DisplayBackendError(DisplayError):
    """The GUI toolkit (PySide6, the ``gui`` extra) is missing or cannot start."""


class ScreenNotFoundError(DisplayError, ParameterError):
    """No screen has the requested name or index; the message lists the screens there are."""


class DisplayGeometryError(DisplayError, ParameterError):
    """A frame cannot be shown pixel for pixel on the chosen screen: wrong size in device
    pixels, or the window did not land on that screen full-size."""


class DisplayFrameError(DisplayError, ParameterError):
    """A frame is not an 8-bit gray (H, W) or 24-bit (H, W, 3) uint8 array."""


class DisplayVerificationError(DisplayError):
    """The window read back differs from the frame that was meant to be shown."""


class DisplayStateError(DisplayError):
    """The display is used while closed."""
